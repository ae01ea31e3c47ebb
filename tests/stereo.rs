//! Stereo: GPU SAD and rectification against their CPU twins (integer disparities exact,
//! sub-pixel within 1e-3), the running sums against brute force, accuracy on the bundled
//! Middlebury Aloe pair, calibration + rectification geometry, file formats, bad input.

mod common;

use rand::{Rng, SeedableRng};
use std::path::PathBuf;
use vigil::cpu::sad as csad;
use vigil::gpu::kernels::sad::{self as gsad, GpuSad, SadUniform};
use vigil::gpu::Exec;
use vigil::image::Gray8;
use vigil::stereo::{calib::Calibration, eval, io, SadParams, StereoError, StereoMatcher};

fn noise_pair(w: usize, h: usize, d: usize, seed: u64) -> (Gray8, Gray8) {
    vigil::bench::synthetic_stereo(w, h, d, seed)
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vigil-stereo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn aloe() -> (Gray8, Gray8, Vec<f32>) {
    let l = Gray8::load(common::asset("stereo/aloe_left.png")).unwrap();
    let r = Gray8::load(common::asset("stereo/aloe_right.png")).unwrap();
    let (w, h, gt) = io::load(&common::asset("stereo/aloe_gt16.png"), 16.0, true).unwrap();
    assert_eq!((w, h), (l.width, l.height));
    (l, r, gt)
}

/// Integer parts equal, sub-pixel values within 1e-3, invalid marks equal.
fn assert_same(gpu: &[f32], cpu: &[f32], what: &str) {
    assert_eq!(gpu.len(), cpu.len());
    let mut bad = 0;
    for (i, (&g, &c)) in gpu.iter().zip(cpu).enumerate() {
        let ok = (g.is_infinite() && c.is_infinite()) || (g - c).abs() <= 1e-3;
        if !ok {
            if bad < 5 {
                eprintln!("{what}: pixel {i}: gpu {g} cpu {c}");
            }
            bad += 1;
        }
    }
    assert_eq!(bad, 0, "{what}: {bad} pixels differ");
}

#[test]
fn running_sums_equal_brute_force() {
    // The CPU twin's tiled running sums against a direct block sum, every block size
    // family (small, odd widths, partial tiles), negative minimum disparity.
    for (i, &(w, h, nd, min, block)) in [
        (37usize, 19usize, 7u32, 0i32, 3u32),
        (70, 23, 12, -3, 5),
        (45, 30, 5, 2, 9),
        (66, 40, 9, 0, 15),
    ]
    .iter()
    .enumerate()
    {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(100 + i as u64);
        let l: Vec<u8> = (0..w * h).map(|_| rng.gen()).collect();
        let r: Vec<u8> = (0..w * h).map(|_| rng.gen()).collect();
        let p = SadParams {
            min_disp: min,
            num_disp: nd,
            block,
            lr_tol: None,
            uniqueness: 0,
            prefilter_cap: if i % 2 == 0 { Some(31) } else { None },
            subpixel: false,
            ..Default::default()
        };
        let u = p.uniform(w, h);
        let pl = csad::prefilter(&l, &r, &u);
        let brute = csad::brute_force_index(&pl, &u);
        let u2 = SadUniform { strip_h: 7, ..u };
        for tw in [8u32, 24, 64] {
            let o = csad::sad_match_tiled(&pl, &u2, tw);
            assert_eq!(o.dint, brute, "case {i} tile {tw}");
        }
        // The shader-shaped loop order (runs of S columns, streaming minimum) agrees with
        // the tiled two-pass one in every output, right view included.
        let lr = SadUniform {
            lr_tol: 1,
            uniqueness: 10,
            subpixel: 1,
            ..u2
        };
        let t = csad::sad_match_tiled(&pl, &lr, 16);
        for s in [2u32, 3, 8] {
            let o = csad::sad_match(&pl, &lr, s);
            assert_eq!(o.dint, t.dint, "case {i} run {s}");
            assert_eq!(o.disp, t.disp, "case {i} run {s}");
            assert_eq!(o.rbest, t.rbest, "case {i} run {s}");
        }
    }
}

#[test]
fn gpu_equals_cpu_on_random_pairs() {
    let Some(g) = common::gpu() else { return };
    let mut sad = GpuSad::new(g);
    let cases = [
        // (w, h, shift, params)
        (
            97,
            41,
            5,
            SadParams {
                num_disp: 16,
                block: 5,
                ..Default::default()
            },
        ),
        (
            130,
            37,
            9,
            SadParams {
                num_disp: 33,
                min_disp: -2,
                block: 3,
                uniqueness: 15,
                texture: 40,
                ..Default::default()
            },
        ),
        (
            80,
            60,
            3,
            SadParams {
                num_disp: 1,
                min_disp: 3,
                block: 7,
                lr_tol: None,
                prefilter_cap: None,
                subpixel: false,
                ..Default::default()
            },
        ),
        (
            // raw intensities on a width that ends inside a packed word
            77,
            33,
            4,
            SadParams {
                num_disp: 12,
                block: 5,
                prefilter_cap: None,
                texture: 30,
                ..Default::default()
            },
        ),
        (
            64,
            50,
            4,
            SadParams {
                num_disp: 20,
                block: 31,
                lr_tol: Some(0),
                sad_max: Some(9000),
                prefilter_cap: Some(15),
                ..Default::default()
            },
        ),
        (
            300,
            20,
            30,
            SadParams {
                num_disp: 256,
                block: 9,
                ..Default::default()
            },
        ),
    ];
    for (i, (w, h, s, p)) in cases.iter().enumerate() {
        let (l, r) = noise_pair(*w, *h, *s, 7 + i as u64);
        p.validate(*w).unwrap();
        let u = p.uniform(*w, *h);
        let gout = sad.run(&l, &r, &u).unwrap();
        let c = csad::sad(&l.data, &r.data, &u);
        let cdisp: Vec<f32> = c.disp.iter().map(|&b| f32::from_bits(b)).collect();
        // Integer disparities exactly (subpixel off: bit-identical).
        if !p.subpixel {
            assert_eq!(gout.disp, cdisp, "case {i}");
        }
        assert_same(&gout.disp, &cdisp, &format!("case {i}"));
        assert_same(&gout.conf, &c.conf, &format!("case {i} confidence"));
        let valid = cdisp.iter().filter(|v| v.is_finite()).count();
        assert!(valid > 0, "case {i}: nothing valid");
    }
}

/// The prefilter's three planes, read back from the GPU, equal the CPU twin's byte for
/// byte: widths 1–9 (words with 1–4 pixels, a single word, the left border in the last
/// word), multiples of 4 (the last word full) and not, x-Sobel at two caps and raw.
#[test]
fn prefilter_planes_equal_cpu_at_every_border() {
    let Some(g) = common::gpu() else { return };
    let mut sad = GpuSad::new(g.clone());
    let mut ring = vigil::gpu::ReadbackRing::new(g.clone(), "test.prefilter");
    let mut cases = 0;
    for (i, &(w, h)) in [
        (1, 3),
        (2, 5),
        (3, 4),
        (4, 6),
        (5, 2),
        (6, 7),
        (7, 1),
        (8, 9),
        (9, 4),
        (16, 8),
        (97, 13),
        (640, 12),
    ]
    .iter()
    .enumerate()
    {
        let (l, r) = noise_pair(w, h, 1, 70 + i as u64);
        for cap in [Some(31), Some(9), None] {
            let p = SadParams {
                num_disp: 4,
                block: 3,
                prefilter_cap: cap,
                ..Default::default()
            };
            let u = p.uniform(w, h);
            sad.upload(&l, &r).unwrap();
            let mut enc = g.encoder("test.prefilter");
            sad.record(&mut enc, w, h, &u, None).unwrap();
            let f = sad.frame().unwrap();
            let words = (f.stride * h * 3 * 4) as u64;
            let t = ring.stage(&mut enc, &[(f.pre, 0, words)]).unwrap();
            let idx = g.submit(enc.finish());
            ring.map(&t, idx);
            let packed: Vec<u32> = ring
                .read_with(t, |out| vigil::gpu::to_vec_of(out[0]))
                .unwrap();
            let stride = f.stride;
            let plane = |k: usize| -> Vec<u8> {
                (0..w * h)
                    .map(|i| {
                        let (x, y) = (i % w, i / w);
                        (packed[(k * h + y) * stride + x / 4] >> (8 * (x % 4))) as u8
                    })
                    .collect()
            };
            let cpu = csad::prefilter(&l.data, &r.data, &u);
            let what = format!("{w}x{h} prefilter_cap={cap:?}");
            assert_eq!(plane(0), cpu.left, "left plane, {what}");
            assert_eq!(plane(1), cpu.right, "right plane, {what}");
            assert_eq!(plane(2), cpu.tex, "texture plane, {what}");
            cases += 1;
        }
    }
    assert_eq!(cases, 36);
}

/// A single pair's matcher (`for_one_pair`, the CLI's) keeps the disparity loop a loop and
/// gives the default matcher's output bit for bit (D = 32: the default unrolls it).
#[test]
fn one_pair_matcher_equals_the_default() {
    let Some(g) = common::gpu() else { return };
    let exec = Exec::Gpu(g);
    let (l, r, _) = aloe();
    let p = SadParams {
        num_disp: 32,
        ..Default::default()
    };
    let mut a = StereoMatcher::new(&exec);
    let mut b = StereoMatcher::new(&exec).for_one_pair();
    if std::env::var_os("VIGIL_SAD_KERNEL").is_none() {
        assert_eq!(a.kernel_shape().as_deref(), Some("pwumxc"));
        assert_eq!(b.kernel_shape().as_deref(), Some("pwmxc"));
    }
    let (da, db) = (
        a.compute(&l, &r, &p).unwrap(),
        b.compute(&l, &r, &p).unwrap(),
    );
    let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&da.data), bits(&db.data));
    assert_eq!(bits(&da.confidence), bits(&db.confidence));
}

#[test]
fn every_match_shape_equals_cpu() {
    // The match kernel's code shapes (`VIGIL_SAD_KERNEL`) give the CPU twin's bits, on a
    // prefiltered case with an odd disparity count (SWAR's last pair half used) and on
    // raw intensities with the largest block SWAR takes (r = 7: sums up to 61 200).
    let Some(g) = common::gpu() else { return };
    let cases = [
        (
            97,
            41,
            5,
            SadParams {
                num_disp: 17,
                min_disp: -1,
                block: 5,
                texture: 30,
                ..Default::default()
            },
        ),
        (
            70,
            36,
            4,
            SadParams {
                num_disp: 12,
                block: 15,
                prefilter_cap: None,
                ..Default::default()
            },
        ),
    ];
    for (i, (w, h, s, p)) in cases.iter().enumerate() {
        let (l, r) = noise_pair(*w, *h, *s, 40 + i as u64);
        p.validate(*w).unwrap();
        let u = p.uniform(*w, *h);
        let c = csad::sad(&l.data, &r.data, &u);
        let cdisp: Vec<f32> = c.disp.iter().map(|&b| f32::from_bits(b)).collect();
        let mut first: Option<(Vec<f32>, Vec<f32>)> = None;
        for shape in ["v1", "pwumxc", "pmx", "wc"] {
            let mut sad = GpuSad::new(g.clone());
            sad.set_variant(gsad::MatchVariant::parse(shape).unwrap());
            let gout = sad.run(&l, &r, &u).unwrap();
            assert_same(&gout.disp, &cdisp, &format!("case {i} shape {shape}"));
            assert_same(
                &gout.conf,
                &c.conf,
                &format!("case {i} shape {shape} confidence"),
            );
            // Every shape gives the first kernel's (v1) bits exactly.
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            match &first {
                None => first = Some((gout.disp, gout.conf)),
                Some((d, f)) => {
                    assert_eq!(bits(&gout.disp), bits(d), "case {i} shape {shape} vs v1");
                    assert_eq!(bits(&gout.conf), bits(f), "case {i} shape {shape} vs v1");
                }
            }
        }
    }
}

#[test]
fn gpu_equals_cpu_on_aloe_crop_and_recovers_shift() {
    let (l, r, _) = aloe();
    let (l, r) = (
        l.crop(100, 60, 160, 90).unwrap(),
        r.crop(100, 60, 160, 90).unwrap(),
    );
    let p = SadParams::default();
    let cpu = StereoMatcher::new(&Exec::Cpu).compute(&l, &r, &p).unwrap();
    if let Some(g) = common::gpu() {
        let gpu = StereoMatcher::new(&Exec::Gpu(g))
            .compute(&l, &r, &p)
            .unwrap();
        assert_same(&gpu.data, &cpu.data, "aloe crop");
        assert_same(&gpu.confidence, &cpu.confidence, "aloe crop confidence");
    }
    assert!(cpu.density() > 0.5, "density {}", cpu.density());
    // A synthetic pair with a known shift: the interior is recovered exactly.
    let (l, r) = noise_pair(120, 40, 7, 3);
    let p = SadParams {
        num_disp: 24,
        block: 7,
        ..Default::default()
    };
    let d = StereoMatcher::new(&Exec::Cpu).compute(&l, &r, &p).unwrap();
    for x in [20usize, 30, 100] {
        assert!((d.get(x, 5) - 7.0).abs() < 0.5, "x={x}: {}", d.get(x, 5));
    }
    assert!((d.get(60, 20) - 14.0).abs() < 0.5, "box: {}", d.get(60, 20));
}

/// Recorded on the bundled Aloe pair (320×277, GT ×16 PNG) with `SadParams::default()`
/// (64 disparities, 9×9, L/R 1 px, uniqueness 15 %, x-Sobel cap 31, sub-pixel):
/// invalid 0.2404, bad-2 0.0357 over valid pixels. OpenCV StereoBM with the same block,
/// range and disp12MaxDiff = 1 (uniqueness 15, texture 10): invalid 0.4039, bad-2 0.0513.
const ALOE_INVALID_MAX: f64 = 0.2405;
const ALOE_BAD2_MAX: f64 = 0.0358;

#[test]
fn aloe_accuracy_no_worse_than_recorded() {
    let (l, r, gt) = aloe();
    let d = StereoMatcher::new(&Exec::Cpu)
        .compute(&l, &r, &SadParams::default())
        .unwrap();
    let e = eval::evaluate(&d.data, &gt).unwrap();
    eprintln!("aloe: {e:?}");
    assert!(e.invalid <= ALOE_INVALID_MAX, "invalid {}", e.invalid);
    assert!(e.bad2 <= ALOE_BAD2_MAX, "bad-2 {}", e.bad2);
    assert!(e.bad1 >= e.bad2 && e.bad2_all >= e.bad2);
    if let Some(g) = common::gpu() {
        let dg = StereoMatcher::new(&Exec::Gpu(g))
            .compute(&l, &r, &SadParams::default())
            .unwrap();
        assert_same(&dg.data, &d.data, "aloe full frame");
    }
}

/// A plain panel at disparity `s`: the noise pair with a flat rectangle at columns
/// `x0..x1` of the left view and `x0 − s..x1 − s` of the right view.
fn panel_pair(w: usize, h: usize, s: usize, x0: usize, x1: usize, seed: u64) -> (Gray8, Gray8) {
    let (mut l, mut r) = noise_pair(w, h, s, seed);
    for y in h / 4..3 * h / 4 {
        for x in x0..x1 {
            l.set(x, y, 140);
            r.set(x - s, y, 140);
        }
    }
    (l, r)
}

#[test]
fn scanline_fill_fills_a_plain_panel_and_gpu_equals_cpu() {
    use vigil::stereo::FillParams;
    let (w, h, s) = (120, 40, 6);
    let (l, r) = panel_pair(w, h, s, 40, 80, 21);
    let base = SadParams {
        num_disp: 16,
        block: 5,
        texture: 60,
        ..Default::default()
    };
    let fill = SadParams {
        fill: Some(FillParams {
            max_gap: 60,
            tol: 1,
            rel: 8,
        }),
        ..base.clone()
    };
    let mut m = StereoMatcher::new(&Exec::Cpu);
    let d0 = m.compute(&l, &r, &base).unwrap();
    let d1 = m.compute(&l, &r, &fill).unwrap();
    let (y, x) = (h / 2, 60);
    assert!(d0.get(x, y).is_infinite(), "the flat interior has no match");
    assert!(
        (d1.get(x, y) - s as f32).abs() <= 1.0,
        "filled with the edges' disparity: {}",
        d1.get(x, y)
    );
    assert_eq!(
        d1.confidence[y * w + x],
        0.0,
        "a filled pixel keeps confidence 0"
    );
    // Pixels valid before keep their value; a run longer than max_gap, or than rel × d,
    // stays invalid.
    for (a, b) in d0.data.iter().zip(&d1.data) {
        assert!(a.is_infinite() || a == b);
    }
    for tight in [
        FillParams {
            max_gap: 10,
            tol: 1,
            rel: 8,
        },
        FillParams {
            max_gap: 60,
            tol: 1,
            rel: 1,
        },
    ] {
        let p = SadParams {
            fill: Some(tight),
            ..base.clone()
        };
        assert!(
            m.compute(&l, &r, &p).unwrap().get(x, y).is_infinite(),
            "{tight:?}"
        );
    }
    // A zero gap is refused.
    let bad = SadParams {
        fill: Some(FillParams {
            max_gap: 0,
            tol: 1,
            rel: 8,
        }),
        ..base.clone()
    };
    assert!(bad.validate(w).is_err());
    let Some(g) = common::gpu() else { return };
    let mut sad = GpuSad::new(g);
    for (i, p) in [
        fill.clone(),
        SadParams {
            lr_tol: None,
            subpixel: false,
            min_disp: -2,
            ..fill.clone()
        },
        SadParams {
            fill: Some(FillParams {
                max_gap: 119,
                tol: 0,
                rel: 40,
            }),
            uniqueness: 0,
            ..fill.clone()
        },
    ]
    .iter()
    .enumerate()
    {
        let u = p.uniform(w, h);
        let gout = sad.run(&l, &r, &u).unwrap();
        let c = csad::sad(&l.data, &r.data, &u);
        let cdisp: Vec<f32> = c.disp.iter().map(|&b| f32::from_bits(b)).collect();
        if !p.subpixel {
            assert_eq!(gout.disp, cdisp, "fill case {i}");
        }
        assert_same(&gout.disp, &cdisp, &format!("fill case {i}"));
        assert_same(&gout.conf, &c.conf, &format!("fill case {i} confidence"));
    }
}

#[test]
fn thresholds_invalidate_what_they_should() {
    // Right half of the left image is flat: no texture there.
    let (mut l, r) = noise_pair(96, 32, 4, 11);
    for y in 0..32 {
        for x in 60..96 {
            l.set(x, y, 128);
        }
    }
    let mut m = StereoMatcher::new(&Exec::Cpu);
    let base = SadParams {
        num_disp: 16,
        block: 5,
        lr_tol: None,
        uniqueness: 0,
        ..Default::default()
    };
    let d = m.compute(&l, &r, &base).unwrap();
    assert!(
        d.get(80, 16).is_finite(),
        "no threshold: every pixel has a match"
    );
    let t = m
        .compute(
            &l,
            &r,
            &SadParams {
                texture: 100,
                ..base.clone()
            },
        )
        .unwrap();
    assert!(
        t.get(80, 16).is_infinite(),
        "flat region must fail the texture test"
    );
    assert!(t.get(20, 16).is_finite(), "textured region passes");
    let s = m
        .compute(
            &l,
            &r,
            &SadParams {
                sad_max: Some(1),
                ..base.clone()
            },
        )
        .unwrap();
    assert!(s.density() < d.density());
    let lr = m
        .compute(
            &l,
            &r,
            &SadParams {
                lr_tol: Some(0),
                ..base.clone()
            },
        )
        .unwrap();
    assert!(lr.density() < d.density() && lr.get(20, 16).is_finite());
    // Confidence: zero exactly where invalid, in [0, 1] elsewhere.
    for (v, c) in lr.data.iter().zip(&lr.confidence) {
        assert!(if v.is_finite() {
            (0.0..=1.0).contains(c)
        } else {
            *c == 0.0
        });
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let (l, r) = noise_pair(64, 20, 3, 1);
    let mut m = StereoMatcher::new(&Exec::Cpu);
    let small = r.crop(0, 0, 60, 20).unwrap();
    let e = m.compute(&l, &small, &SadParams::default()).unwrap_err();
    assert!(matches!(e, StereoError::SizeMismatch { .. }), "{e}");
    assert!(
        e.to_string().contains("64x20") && e.to_string().contains("60x20"),
        "{e}"
    );
    let cases: [(SadParams, &str); 5] = [
        (
            SadParams {
                block: 8,
                ..Default::default()
            },
            "block",
        ),
        (
            SadParams {
                block: 33,
                ..Default::default()
            },
            "block",
        ),
        (
            SadParams {
                num_disp: 0,
                ..Default::default()
            },
            "max_disp",
        ),
        (
            SadParams {
                num_disp: 257,
                ..Default::default()
            },
            "max_disp",
        ),
        // Disparities 0..=99 on a 64-column image: wider than the image.
        (
            SadParams {
                num_disp: 100,
                ..Default::default()
            },
            "wider than the image",
        ),
    ];
    for (p, want) in cases {
        let e = m.compute(&l, &r, &p).unwrap_err();
        assert!(e.to_string().contains(want), "{e} (wanted {want})");
    }
    // Device limits: a frame too big for the storage binding names the limit.
    let mut info = vigil::gpu::GpuInfo {
        name: "test".into(),
        backend: "test".into(),
        device_type: wgpu::DeviceType::Other,
        driver: String::new(),
        driver_info: String::new(),
        max_storage_buffer_binding_size: 128 << 20,
        max_buffer_size: 256 << 20,
        max_compute_workgroup_storage_size: 32768,
        max_compute_invocations_per_workgroup: 1024,
        max_compute_workgroups_per_dimension: 65535,
        timestamp_query: false,
    };
    assert!(gsad::plan(&info, 1280, 960, 256).is_ok());
    let e = gsad::plan(&info, 8192, 8192, 64).unwrap_err();
    assert!(
        e.to_string().contains("max_storage_buffer_binding_size"),
        "{e}"
    );
    // The default match shape keeps its box sums in private memory; the first shape
    // (workgroup box sums) names the workgroup limit it would exceed.
    info.max_compute_workgroup_storage_size = 8192;
    assert!(gsad::plan(&info, 640, 480, 64).is_ok());
    let e = gsad::plan_variant(&info, 640, 480, 64, gsad::MatchVariant::V1).unwrap_err();
    assert!(
        e.to_string().contains("max_compute_workgroup_storage_size"),
        "{e}"
    );
}

#[allow(non_snake_case)]
fn calibration() -> Calibration {
    let R = glam::DMat3::from_axis_angle(glam::DVec3::new(0.3, -1.0, 0.2).normalize(), 0.02);
    let Rr = R.transpose().to_cols_array_2d(); // rows
    Calibration {
        width: 160,
        height: 120,
        left: vigil::stereo::Camera {
            fx: 200.0,
            fy: 201.0,
            cx: 80.0,
            cy: 60.0,
            dist: [-0.05, 0.01, 0.0005, -0.0003, 0.0],
        },
        right: vigil::stereo::Camera {
            fx: 205.0,
            fy: 204.0,
            cx: 82.0,
            cy: 59.0,
            dist: [0.02, 0.0, 0.0, 0.0, 0.0],
        },
        R: Rr,
        T: [-0.12, 0.002, 0.001],
    }
}

fn write(name: &str, text: &str) -> PathBuf {
    let p = tmp(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[allow(non_snake_case)]
#[test]
fn rectification_aligns_rows_and_maps_hit_the_raw_pixels() {
    use glam::{DMat3, DVec3};
    let c0 = calibration();
    let c = Calibration::load(write("c.toml", &vigil::stereo::calib::to_toml(&c0))).unwrap();
    assert_eq!(c, c0, "TOML round trip");
    let rc = c.rectify();
    let m3 = |a: &[[f64; 3]; 3]| DMat3::from_cols_array_2d(a).transpose();
    let (R, R1, R2) = (m3(&c.R), m3(&rc.R1), m3(&rc.R2));
    let T = DVec3::from_array(c.T);
    assert!(
        (rc.baseline - T.length()).abs() < 1e-9,
        "baseline {}",
        rc.baseline
    );
    for &(u, v, z) in &[(40.0, 30.0, 2.0), (100.0, 70.0, 5.0), (150.0, 110.0, 1.5)] {
        // A point seen at rectified left pixel (u, v) at depth z.
        let X1 = DVec3::new((u - rc.cx) * z / rc.f, (v - rc.cy) * z / rc.f, z);
        let X = R1.transpose() * X1;
        let X2 = R2 * (R * X + T);
        let (u2, v2) = (rc.f * X2.x / X2.z + rc.cx, rc.f * X2.y / X2.z + rc.cy);
        assert!((v2 - v).abs() < 1e-6, "rows differ: {v} vs {v2}");
        assert!((X2.z - z).abs() < 1e-9);
        assert!(
            ((u - u2) - rc.f * rc.baseline / z).abs() < 1e-6,
            "disparity"
        );
        // The left table at (u, v) points at the distorted raw projection of X.
        let (xd, yd) = c.left.distort(X.x / X.z, X.y / X.z);
        let (ru, rv) = (c.left.fx * xd + c.left.cx, c.left.fy * yd + c.left.cy);
        let i = v as usize * rc.width + u as usize;
        let s = 32.0;
        assert!(
            (rc.maps[0][i] as f64 / s - ru).abs() < 0.02,
            "map x {} vs {ru}",
            rc.maps[0][i] as f64 / s
        );
        assert!((rc.maps[1][i] as f64 / s - rv).abs() < 0.02, "map y");
    }
    // Undistortion inverts distortion.
    let (x, y) = c.left.undistort_pixel(10.0, 100.0);
    let (xd, yd) = c.left.distort(x, y);
    assert!(
        (c.left.fx * xd + c.left.cx - 10.0).abs() < 1e-6
            && (c.left.fy * yd + c.left.cy - 100.0).abs() < 1e-6
    );
    // GPU remap + SAD equals the CPU twins on a rectified pair.
    let (l, r) = noise_pair(160, 120, 6, 21);
    let p = SadParams {
        num_disp: 24,
        block: 7,
        ..Default::default()
    };
    let mut mc = StereoMatcher::new(&Exec::Cpu);
    mc.set_rectification(Some(rc.clone()));
    let dc = mc.compute(&l, &r, &p).unwrap();
    let (rl, _) = vigil::cpu::rectify::rectify_pair(&rc, &l, &r).unwrap();
    assert_ne!(rl, l, "rectification changes the image");
    if let Some(g) = common::gpu() {
        let mut mg = StereoMatcher::new(&Exec::Gpu(g));
        mg.set_rectification(Some(rc.clone()));
        let dg = mg.compute(&l, &r, &p).unwrap();
        assert_same(&dg.data, &dc.data, "rectified pair");
        // Second frame reuses tables and buffers.
        let dg2 = mg.compute(&l, &r, &p).unwrap();
        assert_eq!(dg2, dg);
    }
    let e = mc
        .compute(
            &l.crop(0, 0, 100, 120).unwrap(),
            &r.crop(0, 0, 100, 120).unwrap(),
            &p,
        )
        .unwrap_err();
    assert!(e.to_string().contains("calibration"), "{e}");
}

#[test]
fn calibration_errors_name_file_and_field() {
    let good = vigil::stereo::calib::to_toml(&calibration());
    let zero = good.replacen("fx = 200.0", "fx = 0.0", 1);
    let p = write("zero.toml", &zero);
    let e = Calibration::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("zero.toml") && e.contains("left.fx") && e.contains("positive"),
        "{e}"
    );
    let missing = good.replacen("cy = 59.0\n", "", 1);
    let e = Calibration::load(write("missing.toml", &missing))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("missing.toml") && e.contains("right.cy") && e.contains("missing"),
        "{e}"
    );
    let no_t = good.replacen("T = [", "Tx = [", 1);
    let e = Calibration::load(write("no_t.toml", &no_t))
        .unwrap_err()
        .to_string();
    assert!(e.contains("stereo.T"), "{e}");
    let e = Calibration::load(write("bad.toml", "image_size = [10, "))
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.toml"), "{e}");
    let e = Calibration::load(tmp("nope.toml")).unwrap_err().to_string();
    assert!(e.contains("nope.toml"), "{e}");
    let not_rot = good.replacen("R = [[", "R = [[2.0, 0.0, 0.0], [", 1);
    assert!(Calibration::load(write("rot.toml", &not_rot)).is_err());
    // OpenCV FileStorage YAML with the same numbers.
    let c = calibration();
    let m = |k: &vigil::stereo::Camera| {
        format!(
            "[ {}, 0., {}, 0., {}, {}, 0., 0., 1. ]",
            k.fx, k.cx, k.fy, k.cy
        )
    };
    let d = |k: &vigil::stereo::Camera| {
        format!(
            "[ {}, {}, {}, {}, {} ]",
            k.dist[0], k.dist[1], k.dist[2], k.dist[3], k.dist[4]
        )
    };
    let r = c.R;
    let yaml = format!(
        "%YAML:1.0\n---\nimage_width: 160\nimage_height: 120\nM1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: {}\nD1: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: {}\nM2: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: {}\nD2: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: {}\nR: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {}, {}, {},\n       {}, {}, {},\n       {}, {}, {} ]\nT: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ -0.12, 0.002, 0.001 ]\n",
        m(&c.left), d(&c.left), m(&c.right), d(&c.right),
        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2]
    );
    let y = Calibration::load(write("calib.yml", &yaml)).unwrap();
    assert_eq!(y, c);
    let e = Calibration::load(write("nod2.yml", &yaml.replace("D2:", "X2:")))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("nod2.yml") && !e.contains("D1") && e.contains("D2"),
        "{e}"
    );
}

#[test]
fn disparity_files_keep_invalid() {
    let inf = f32::INFINITY;
    let d = vigil::stereo::Disparity {
        width: 3,
        height: 2,
        data: vec![1.5, inf, 0.0, 63.25, 2.0, inf],
        confidence: vec![1.0; 6],
    };
    let pfm = tmp("d.pfm");
    io::save(&pfm, &d).unwrap();
    let (w, h, v) = io::load(&pfm, 16.0, true).unwrap();
    assert_eq!((w, h), (3, 2));
    assert_eq!(v, d.data, "PFM keeps values and inf exactly");
    // Middlebury order: the file's first row is the bottom image row.
    let bytes = std::fs::read(&pfm).unwrap();
    let hdr = b"Pf\n3 2\n-1.0\n".len();
    assert_eq!(
        f32::from_le_bytes(bytes[hdr..hdr + 4].try_into().unwrap()),
        63.25
    );
    let png = tmp("d.png");
    io::save(&png, &d).unwrap();
    let (_, _, v) = io::load(&png, 16.0, true).unwrap();
    assert_eq!(
        v,
        vec![1.5, inf, 1.0 / 16.0, 63.25, 2.0, inf],
        "16-bit PNG: x16, 0 = invalid"
    );
    let neg = vigil::stereo::Disparity {
        data: vec![-1.0; 6],
        ..d.clone()
    };
    assert!(io::save(&png, &neg)
        .unwrap_err()
        .to_string()
        .contains("pfm"));
    io::save_preview(&tmp("p.png"), &d, None).unwrap();
    assert!(io::load(&write("x.pfm", "P5\n1 1\n255\n"), 1.0, false).is_err());
    assert!(io::save(&tmp("d.txt"), &d).is_err());
    // Reconstruction: Z = f b / d.
    let g = vigil::stereo::reconstruct::StereoGeometry::new(100.0, 1.0, 0.5, 0.2).unwrap();
    let pts = vigil::stereo::reconstruct::points(&d, &g, None);
    assert_eq!(pts.len(), 3, "invalid and zero disparities give no point");
    assert!((pts[0].p[2] - 100.0 * 0.2 / 1.5).abs() < 1e-9);
    let ply = tmp("p.ply");
    vigil::stereo::reconstruct::write_ply(&ply, &pts).unwrap();
    let text = std::fs::read_to_string(&ply).unwrap();
    assert!(text.starts_with("ply\n") && text.contains("element vertex 3"));
    assert_eq!(text.lines().count(), 11 + 3);
}
