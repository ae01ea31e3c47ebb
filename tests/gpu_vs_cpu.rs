//! GPU kernels against their CPU twins: exact for every integer output (median bytes,
//! histogram, levels, labels, component sums), on seeded random images and the real
//! side-scan crop.

mod common;

use rand::{Rng, SeedableRng};
use vigil::frontend::{FrontEndParams, Level, Readback};
use vigil::gpu::kernels::frontend::{GpuFrontEnd, Stages};
use vigil::image::Gray8;

fn random_image(w: usize, h: usize, seed: u64) -> Gray8 {
    vigil::bench::synthetic_sonar(w, h, seed)
}

fn noise(w: usize, h: usize, seed: u64) -> Gray8 {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    Gray8::from_vec(w, h, (0..w * h).map(|_| rng.gen()).collect()).unwrap()
}

const ALL: Readback = Readback {
    filtered: true,
    labels: true,
};

#[test]
fn median_matches_cpu_for_every_window() {
    let Some(g) = common::gpu() else { return };
    let mut fe = GpuFrontEnd::new(g);
    // Odd widths exercise the padded last word of each row.
    for (i, k) in (1..=15u32).step_by(2).enumerate() {
        let img = noise(37 + i, 23, k as u64);
        let p = FrontEndParams {
            median: k,
            ..Default::default()
        };
        let gpu = fe
            .run(&img, &p, ALL, Stages::MedianOnly)
            .unwrap()
            .filtered
            .unwrap();
        let cpu = vigil::cpu::median::median(&img, k);
        assert_eq!(gpu, cpu, "median k={k}");
    }
}

#[test]
fn front_end_matches_cpu_on_random_frames() {
    let Some(g) = common::gpu() else { return };
    let mut fe = GpuFrontEnd::new(g);
    let cases = [
        (
            97,
            61,
            3u32,
            Level::Percentile(97.0),
            Level::Percentile(99.0),
        ),
        (
            160,
            120,
            5,
            Level::Percentile(90.0),
            Level::Percentile(99.5),
        ),
        (201, 99, 7, Level::Absolute(60), Level::Absolute(140)),
        (64, 64, 1, Level::Percentile(50.0), Level::Absolute(200)),
    ];
    for (seed, &(w, h, k, low, high)) in cases.iter().enumerate() {
        let img = random_image(w, h, seed as u64 + 10);
        let p = FrontEndParams {
            median: k,
            low,
            high,
            max_components: 4096,
        };
        let gpu = fe.run(&img, &p, ALL, Stages::All).unwrap();
        let cpu = vigil::cpu::frontend::run(&img, &p, ALL).unwrap();
        assert!(
            !cpu.components.is_empty(),
            "case {seed} has no components: a useless case"
        );
        assert_eq!(gpu.histogram, cpu.histogram, "histogram case {seed}");
        assert_eq!(
            (gpu.low, gpu.high),
            (cpu.low, cpu.high),
            "levels case {seed}"
        );
        assert_eq!(gpu.labels, cpu.labels, "labels case {seed}");
        assert_eq!(gpu.components, cpu.components, "components case {seed}");
        assert_eq!(gpu, cpu, "case {seed}");
    }
}

#[test]
fn dense_noise_labels_match() {
    // Half the pixels foreground: long, tangled components stress the lock-free union.
    let Some(g) = common::gpu() else { return };
    let mut fe = GpuFrontEnd::new(g);
    let img = noise(131, 77, 99);
    let p = FrontEndParams {
        median: 1,
        low: Level::Absolute(128),
        high: Level::Absolute(250),
        max_components: 4096,
    };
    let gpu = fe.run(&img, &p, ALL, Stages::All).unwrap();
    let cpu = vigil::cpu::frontend::run(&img, &p, ALL).unwrap();
    assert_eq!(gpu, cpu);
}

#[test]
fn real_sonar_crop_matches_cpu() {
    let img = Gray8::load(common::asset("sonar/pyhum_b002_640x480.png")).unwrap();
    assert_eq!((img.width, img.height), (640, 480));
    let p = FrontEndParams::default();
    let cpu = vigil::cpu::frontend::run(&img, &p, ALL).unwrap();
    assert!(
        cpu.components.len() > 10,
        "{} components",
        cpu.components.len()
    );
    let Some(_) = common::gpu() else { return };
    // A private context, so pipelines built by tests running in parallel do not count.
    let g = std::sync::Arc::new(vigil::gpu::Gpu::new().unwrap());
    let mut fe = GpuFrontEnd::new(g.clone());
    let gpu = fe.run(&img, &p, ALL, Stages::All).unwrap();
    assert_eq!(gpu, cpu);
    // A second frame of the same size builds no new pipeline.
    let n = g.cached_pipelines();
    let again = fe.run(&img, &p, ALL, Stages::All).unwrap();
    assert_eq!(again, cpu);
    assert_eq!(g.cached_pipelines(), n);
}

#[test]
fn hysteresis_keeps_only_seeded_components() {
    // Two weak plateaus (100), one with a bright seed (250): only that one is kept, whole.
    let mut img = Gray8::new(40, 20).unwrap();
    for y in 5..12 {
        for x in 3..10 {
            img.set(x, y, 100);
        }
        for x in 20..30 {
            img.set(x, y, 100);
        }
    }
    img.set(25, 8, 250);
    let p = FrontEndParams {
        median: 1,
        low: Level::Absolute(90),
        high: Level::Absolute(200),
        max_components: 16,
    };
    let cpu = vigil::cpu::frontend::run(&img, &p, ALL).unwrap();
    assert_eq!(cpu.components.len(), 1);
    assert_eq!(cpu.components[0].area, 70);
    assert_eq!(cpu.components[0].min_x, 20);
    if let Some(g) = common::gpu() {
        let gpu = GpuFrontEnd::new(g).run(&img, &p, ALL, Stages::All).unwrap();
        assert_eq!(gpu, cpu);
    }
}

#[test]
fn host_device_is_accepted() {
    // A host application hands vigil its own Device + Queue.
    let Some(g) = common::gpu() else { return };
    let exec = vigil::gpu::Exec::from_device(g.device.clone(), g.queue.clone());
    let img = random_image(80, 60, 3);
    let p = FrontEndParams::default();
    let out = vigil::frontend::FrontEnd::new(&exec)
        .run(&img, &p, Readback::default())
        .unwrap();
    assert_eq!(
        out,
        vigil::cpu::frontend::run(&img, &p, Readback::default()).unwrap()
    );
}

#[test]
fn bad_parameters_are_errors() {
    let img = random_image(32, 32, 1);
    let mut fe = vigil::frontend::FrontEnd::new(&vigil::gpu::Exec::Cpu);
    for (p, needle) in [
        (
            FrontEndParams {
                median: 4,
                ..Default::default()
            },
            "median window 4",
        ),
        (
            FrontEndParams {
                median: 17,
                ..Default::default()
            },
            "median window 17",
        ),
        (
            FrontEndParams {
                low: Level::Absolute(200),
                high: Level::Absolute(100),
                ..Default::default()
            },
            "low threshold",
        ),
        (
            FrontEndParams {
                low: Level::Percentile(f64::NAN),
                ..Default::default()
            },
            "percentile",
        ),
    ] {
        let e = fe
            .run(&img, &p, Readback::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "{e}");
    }
}

#[test]
fn component_longer_than_the_driver_loop_limit_is_exact() {
    // A comb: one bottom row joins 320 one-pixel teeth, 200 rows high: a single component
    // of ~64 000 runs, more than llvmpipe's 65 535-iteration budget allows one invocation
    // to walk together with its other loops.
    let (w, h) = (640, 201);
    let mut img = Gray8::new(w, h).unwrap();
    for y in 0..h {
        for x in 0..w {
            if y == h - 2 || (x % 2 == 1 && y >= 1 && x < w - 1) {
                img.set(x, y, 200);
            }
        }
    }
    let p = FrontEndParams {
        median: 1,
        low: Level::Absolute(100),
        high: Level::Absolute(150),
        max_components: 16,
    };
    let cpu = vigil::cpu::frontend::run(&img, &p, Readback::default()).unwrap();
    assert_eq!(cpu.components.len(), 1);
    let Some(g) = common::gpu() else { return };
    let gpu = GpuFrontEnd::new(g)
        .run(&img, &p, Readback::default(), Stages::All)
        .unwrap();
    assert_eq!(gpu, cpu);
}

#[test]
fn more_than_the_component_cap_keeps_the_same_set_on_gpu_and_cpu() {
    // A 641×479 noise frame with ~3,000 seeded components against the default cap of 1,024.
    // Before: the GPU kept whichever components won the atomics (961–980 blobs over six
    // runs, three different CSVs) and nobody checked `overflow`.
    let img = noise(641, 479, 77);
    let p = FrontEndParams {
        median: 1,
        low: Level::Absolute(180),
        high: Level::Absolute(250),
        max_components: 1024,
    };
    let cpu = vigil::cpu::frontend::run(&img, &p, ALL).unwrap();
    let all = vigil::cpu::frontend::run(
        &img,
        &FrontEndParams {
            max_components: u32::MAX,
            ..p
        },
        ALL,
    )
    .unwrap();
    assert!(all.components.len() > 1024, "{}", all.components.len());
    assert!(!all.overflow);
    assert!(cpu.overflow);
    assert_eq!(cpu.components.len(), 1024);
    // The kept set: the 1,024 smallest roots, sums untouched.
    assert_eq!(cpu.components[..], all.components[..1024]);
    let labels = cpu.labels.as_ref().unwrap();
    let last = cpu.components[1023].root;
    assert!(labels.iter().all(|&l| l == u32::MAX || l <= last));
    let Some(g) = common::gpu() else { return };
    let mut fe = GpuFrontEnd::new(g);
    for run in 0..3 {
        let gpu = fe.run(&img, &p, ALL, Stages::All).unwrap();
        assert!(gpu.overflow, "run {run}");
        assert_eq!(gpu.components, cpu.components, "run {run}");
        assert_eq!(gpu.labels, cpu.labels, "run {run}");
        assert_eq!(gpu.filtered, cpu.filtered, "run {run}");
    }
    // Below the cap nothing changes and overflow stays false.
    let small = FrontEndParams {
        max_components: 100_000,
        ..p
    };
    let gpu = fe.run(&img, &small, ALL, Stages::All).unwrap();
    assert!(!gpu.overflow);
    assert_eq!(gpu.components, all.components);
}
