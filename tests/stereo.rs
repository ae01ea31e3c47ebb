//! Stereo: GPU SAD and rectification against their CPU twins (integer disparities exact,
//! sub-pixel within 1e-3), the running sums against brute force, accuracy on the bundled
//! Middlebury Aloe pair, calibration + rectification geometry, file formats, bad input.

mod common;

use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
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
        for tw in [8u32, 24, 64] {
            let u2 = SadUniform { strip_h: 7, ..u };
            let o = csad::sad_match(&pl, &u2, tw);
            assert_eq!(o.dint, brute, "case {i} tile {tw}");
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
        let tw = gsad::tile_width(p.num_disp, gsad::WG_BUDGET).unwrap();
        let c = csad::sad(&l.data, &r.data, &u, tw);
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
