//! GPU kernels against their CPU twins: exact for every integer output (median bytes,
//! histogram, levels, labels, component sums), on seeded random images and the real
//! side-scan crop.

mod common;

use rand::{Rng, SeedableRng};
use vigil::frontend::{Detection, FrontEndParams, Level, RangeAxis, RangeLevels, Readback};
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
        // Taller than two histogram workgroups (HIST_ROWS = 256 rows), with a partial last
        // word: workgroups' partial histograms are merged, and the last word counted per
        // pixel.
        (
            203,
            530,
            5,
            Level::Percentile(97.0),
            Level::Percentile(99.0),
        ),
    ];
    for fuse in [true, false] {
        fe.fuse_median_histogram = fuse;
        for (seed, &(w, h, k, low, high)) in cases.iter().enumerate() {
            let img = random_image(w, h, seed as u64 + 10);
            let p = FrontEndParams {
                median: k,
                low,
                high,
                max_components: 4096,
                ..Default::default()
            };
            let gpu = fe.run(&img, &p, ALL, Stages::All).unwrap();
            let cpu = vigil::cpu::frontend::run(&img, &p, ALL).unwrap();
            assert!(
                !cpu.components.is_empty(),
                "case {seed} fuse={fuse} has no components: a useless case"
            );
            assert_eq!(
                gpu.histogram, cpu.histogram,
                "histogram case {seed} fuse={fuse}"
            );
            assert_eq!(
                (gpu.low, gpu.high),
                (cpu.low, cpu.high),
                "levels case {seed} fuse={fuse}"
            );
            assert_eq!(gpu.labels, cpu.labels, "labels case {seed} fuse={fuse}");
            assert_eq!(
                gpu.components, cpu.components,
                "components case {seed} fuse={fuse}"
            );
            assert_eq!(gpu, cpu, "case {seed} fuse={fuse}");
        }
    }
}

#[test]
fn dense_noise_labels_match() {
    // Half the pixels foreground: long, tangled components stress the lock-free union.
    // 201×99: the last band of 8 rows of segments reaches past the dispatch's rounding
    // to 64 invocations, so a band left out would lose foreground.
    let Some(g) = common::gpu() else { return };
    let mut fe = GpuFrontEnd::new(g);
    for (w, h, seed) in [(131, 77, 99), (201, 99, 98)] {
        let img = noise(w, h, seed);
        let p = FrontEndParams {
            median: 1,
            low: Level::Absolute(128),
            high: Level::Absolute(250),
            max_components: 4096,
            ..Default::default()
        };
        let gpu = fe.run(&img, &p, ALL, Stages::All).unwrap();
        let cpu = vigil::cpu::frontend::run(&img, &p, ALL).unwrap();
        assert_eq!(gpu, cpu, "{w}x{h}");
    }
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
        ..Default::default()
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
        ..Default::default()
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
        ..Default::default()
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

/// Range-normalised levels: every band layout (1 band, bands not dividing the axis, one
/// band per row, both axes), every output (filtered image before masking, per-band
/// histograms summed, band levels, labels, components) identical on GPU and CPU.
#[test]
fn range_levels_match_cpu_on_random_frames() {
    let Some(g) = common::gpu() else { return };
    let mut fe = GpuFrontEnd::new(g);
    let cases = [
        (97, 61, 3u32, 1u32, RangeAxis::Rows, 50.0, 1.5, 2.2, 8u8),
        (160, 120, 5, 7, RangeAxis::Rows, 40.0, 1.8, 2.5, 16),
        (90, 100, 5, 64, RangeAxis::Rows, 50.0, 2.0, 3.0, 12),
        (201, 99, 3, 13, RangeAxis::Columns, 60.0, 1.4, 1.9, 20),
        (37, 23, 1, 64, RangeAxis::Columns, 50.0, 1.2, 1.6, 1),
        // Bands of 300 rows: two histogram workgroups per band, the second one partial.
        (150, 600, 3, 2, RangeAxis::Rows, 50.0, 1.5, 2.2, 8),
    ];
    for fuse in [true, false] {
        fe.fuse_median_histogram = fuse;
        for (seed, &(w, h, k, bands, axis, noise, lo, hi, floor)) in cases.iter().enumerate() {
            let img = random_image(w, h, seed as u64 + 40);
            let p = FrontEndParams {
                median: k,
                max_components: 4096,
                detection: Detection::Range(RangeLevels {
                    bands,
                    noise,
                    low_factor: lo,
                    high_factor: hi,
                    floor,
                    axis,
                }),
                ..Default::default()
            };
            let gpu = fe.run(&img, &p, ALL, Stages::All).unwrap();
            let cpu = vigil::cpu::frontend::run(&img, &p, ALL).unwrap();
            assert!(
                !cpu.components.is_empty(),
                "case {seed} fuse={fuse} has no components: a useless case"
            );
            assert!(
                cpu.band_levels.len() > 1 || bands == 1,
                "case {seed} fuse={fuse}: {:?}",
                cpu.band_levels
            );
            assert_eq!(
                gpu.filtered, cpu.filtered,
                "filtered case {seed} fuse={fuse}"
            );
            assert_eq!(
                gpu.histogram, cpu.histogram,
                "histogram case {seed} fuse={fuse}"
            );
            assert_eq!(
                gpu.band_levels, cpu.band_levels,
                "levels case {seed} fuse={fuse}"
            );
            assert_eq!(gpu.labels, cpu.labels, "labels case {seed} fuse={fuse}");
            assert_eq!(
                gpu.components, cpu.components,
                "components case {seed} fuse={fuse}"
            );
            assert_eq!(gpu, cpu, "case {seed} fuse={fuse}");
            // The same frame in the global mode right after: no state leaks between modes.
            let pg = FrontEndParams {
                detection: Detection::Global,
                ..p
            };
            assert_eq!(
                fe.run(&img, &pg, ALL, Stages::All).unwrap(),
                vigil::cpu::frontend::run(&img, &pg, ALL).unwrap(),
                "global after range, case {seed} fuse={fuse}"
            );
        }
    }
}

#[test]
fn range_levels_match_cpu_on_the_real_crop() {
    let img = Gray8::load(common::asset("sonar/b002_crop.png")).unwrap();
    let p = FrontEndParams {
        median: 7,
        // The crop is a log-compressed display (gray 85..220, band medians 130..190): the
        // defaults (2 and 3 × the band median) find nothing there; 1.1 and 1.2 do.
        detection: Detection::Range(RangeLevels {
            axis: RangeAxis::Columns,
            low_factor: 1.1,
            high_factor: 1.2,
            ..Default::default()
        }),
        ..Default::default()
    };
    let cpu = vigil::cpu::frontend::run(&img, &p, ALL).unwrap();
    assert_eq!(cpu.band_levels.len(), 16);
    assert!(
        !cpu.components.is_empty(),
        "levels {:?}, histogram {:?}",
        cpu.band_levels,
        cpu.histogram
    );
    let global = FrontEndParams {
        median: 7,
        low: Level::Percentile(98.0),
        high: Level::Percentile(99.7),
        ..Default::default()
    };
    let cg = vigil::cpu::frontend::run(&img, &global, ALL).unwrap();
    let big = |o: &vigil::frontend::FrontEndOutput| {
        o.components
            .iter()
            .filter(|c| c.area >= 6 && !c.touches_border(o.width, o.height))
            .count()
    };
    println!(
        "b002 crop: range levels (16 bands of columns, 1.1/1.2 × median): {} components ({} of ≥ 6 px off the border), band levels {:?}; global 98 %/99.7 %: {} components ({})",
        cpu.components.len(),
        big(&cpu),
        cpu.band_levels,
        cg.components.len(),
        big(&cg)
    );
    let Some(g) = common::gpu() else { return };
    let gpu = GpuFrontEnd::new(g).run(&img, &p, ALL, Stages::All).unwrap();
    assert_eq!(gpu, cpu);
}

/// The CPU twin's range mode against a direct definition: a pixel is foreground iff it is
/// ≥ its own band's low level; an 8-connected foreground component is kept iff one of its
/// pixels is ≥ its own band's high level (flood fill, no shared code).
#[test]
fn range_levels_hysteresis_matches_a_flood_fill() {
    for (seed, axis) in [(5u64, RangeAxis::Rows), (6, RangeAxis::Columns)] {
        let img = random_image(120, 90, seed);
        let r = RangeLevels {
            bands: 9,
            noise: 50.0,
            low_factor: 1.3,
            high_factor: 1.8,
            floor: 10,
            axis,
        };
        let p = FrontEndParams {
            median: 3,
            max_components: 4096,
            detection: Detection::Range(r),
            ..Default::default()
        };
        let out = vigil::cpu::frontend::run(&img, &p, ALL).unwrap();
        let f = out.filtered.as_ref().unwrap();
        let (w, h) = (f.width, f.height);
        let len = if axis == RangeAxis::Rows { h } else { w };
        let size = len.div_ceil(9);
        // Levels from the definition: percentile of each band, times the factors.
        let mut lv = Vec::new();
        for b in 0..len.div_ceil(size) {
            let mut v: Vec<u8> = Vec::new();
            for y in 0..h {
                for x in 0..w {
                    let rr = if axis == RangeAxis::Rows { y } else { x };
                    if rr / size == b {
                        v.push(f.data[y * w + x]);
                    }
                }
            }
            v.sort();
            let noise = v[(v.len() - 1) / 2] as f64; // the 50 % order statistic
            let hi = (noise * 1.8).round().clamp(10.0, 255.0) as u8;
            let lo = ((noise * 1.3).round().clamp(10.0, 255.0) as u8).min(hi);
            lv.push((lo, hi));
        }
        assert_eq!(out.band_levels, lv, "seed {seed}");
        let band = |x: usize, y: usize| (if axis == RangeAxis::Rows { y } else { x }) / size;
        let fg = |x: usize, y: usize| f.data[y * w + x] >= lv[band(x, y)].0;
        let mut keep = vec![false; w * h];
        let mut seen = vec![false; w * h];
        let mut kept_components = 0;
        for s in 0..w * h {
            if seen[s] || !fg(s % w, s / w) {
                continue;
            }
            let (mut stack, mut comp, mut seeded) = (vec![s], Vec::new(), false);
            seen[s] = true;
            while let Some(i) = stack.pop() {
                let (x, y) = (i % w, i / w);
                comp.push(i);
                seeded |= f.data[i] >= lv[band(x, y)].1;
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                        if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                            continue;
                        }
                        let j = ny as usize * w + nx as usize;
                        if !seen[j] && fg(nx as usize, ny as usize) {
                            seen[j] = true;
                            stack.push(j);
                        }
                    }
                }
            }
            if seeded {
                kept_components += 1;
                for i in comp {
                    keep[i] = true;
                }
            }
        }
        let mask: Vec<bool> = out
            .labels
            .as_ref()
            .unwrap()
            .iter()
            .map(|&l| l != u32::MAX)
            .collect();
        assert_eq!(mask, keep, "seed {seed}");
        assert_eq!(out.components.len(), kept_components, "seed {seed}");
        assert!(kept_components > 3, "seed {seed}: a useless case");
        // Kept pixels keep their gray values in the moments.
        let si: u64 = out.components.iter().map(|c| c.si).sum();
        let direct: u64 = (0..w * h)
            .filter(|&i| keep[i])
            .map(|i| f.data[i] as u64)
            .sum();
        assert_eq!(si, direct, "seed {seed}");
    }
}

/// Frames in flight (frame i + 1 submitted before frame i is collected, as the sequence
/// runners overlap them) give the CPU twin's output exactly, including the frames the
/// collect step completes by a fallback: a component longer than the driver's loop limit
/// (CPU twin), more components than the cap (uncapped re-run, while the next frame is in
/// flight), and frame sizes that change between frames in flight (buffers remade).
#[test]
fn frames_in_flight_match_the_cpu_twin_with_fallbacks() {
    let Some(g) = common::gpu() else { return };
    // the comb of component_longer_than_the_driver_loop_limit_is_exact
    let (w, h) = (640, 201);
    let mut comb = Gray8::new(w, h).unwrap();
    for y in 0..h {
        for x in 0..w {
            if y == h - 2 || (x % 2 == 1 && y >= 1 && x < w - 1) {
                comb.set(x, y, 200);
            }
        }
    }
    let absolute = FrontEndParams {
        median: 1,
        low: Level::Absolute(180),
        high: Level::Absolute(250),
        max_components: 1024,
        ..Default::default()
    };
    let comb_p = FrontEndParams {
        low: Level::Absolute(100),
        high: Level::Absolute(150),
        max_components: 16,
        ..absolute
    };
    let default = FrontEndParams::default();
    let frames: Vec<(Gray8, FrontEndParams, &str)> = vec![
        (random_image(320, 240, 1), default, "synthetic 320×240"),
        (noise(641, 479, 77), absolute, "over the cap"),
        (
            random_image(320, 240, 2),
            default,
            "synthetic after the overflow",
        ),
        (comb, comb_p, "loop limit"),
        (random_image(200, 150, 3), default, "smaller frame"),
        (noise(641, 479, 78), absolute, "over the cap, last"),
    ];
    let mut fe = GpuFrontEnd::new(g);
    for rb in [ALL, Readback::default()] {
        let mut next = Some(
            fe.submit(&frames[0].0, &frames[0].1, rb, Stages::All)
                .unwrap(),
        );
        for (i, (img, p, what)) in frames.iter().enumerate() {
            let cur = next.take().unwrap();
            if let Some((n, np, _)) = frames.get(i + 1) {
                next = Some(fe.submit(n, np, rb, Stages::All).unwrap());
            }
            let got = fe.collect(cur).unwrap();
            let cpu = vigil::cpu::frontend::run(img, p, rb).unwrap();
            assert_eq!(got, cpu, "frame {i} ({what}), labels {}", rb.labels);
        }
    }
    assert!(
        vigil::cpu::frontend::run(&frames[1].0, &frames[1].1, ALL)
            .unwrap()
            .overflow
    );
}
