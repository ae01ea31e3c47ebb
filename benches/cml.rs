//! CML back-end benchmarks (CPU): one frame step of the associator, i.e. constant-velocity
//! prediction + gating + clustering + Reid hypotheses (Murty k-best) + N-scan commit +
//! the stacked Joseph-form EKF update(s) of the stochastic map.
//!
//! Fixture: `vigil::track::scenario::steady_state` — a map of `N` targets of which
//! `min(N, 20)` are in the 90° / 10 m sector (the rest behind the vehicle), P_D = 1, `c`
//! uniform clutter returns per frame; position-only returns; default `TrackerParams`
//! (P_D 0.9, K = 10 hypotheses per cluster, N-scan 3, gate 0.99) with β from the counts.
//! Timed over a sequence of frames after 5 warm-up frames.
//!
//! * `mht_frame/in_view20_returns40`   — 20 targets in view, 20 + 20 clutter = 40 returns
//! * `mht_frame/map200_returns40`      — the same with a 200-target map
//! * `mht_map_size/N`                  — N = 10 … 500, 20 clutter
//! * `mht_clutter/c`                   — 20-target map, c = 0 … 80 clutter
//! * `gnn_frame/…`                     — the GNN associator on the first two fixtures
//!
//! Throughput is in returns (observations) per second.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::time::{Duration, Instant};
use vigil::slam::{ObservationFrame, StochasticMap};
use vigil::track::scenario::steady_state;
use vigil::track::{Associator, Gnn, Mht, TrackerParams};

const WARMUP: usize = 5;
const FRAMES: usize = 60;

fn params(fov: vigil::slam::FieldOfView, clutter: usize) -> TrackerParams {
    TrackerParams {
        fov: Some(fov),
        ..TrackerParams::default()
    }
    .with_counts((clutter as f64).max(0.5), 0.05, fov.area())
}

/// Time `frames[WARMUP..]` steps of a warmed-up associator, restarting from the warm
/// state when the sequence runs out.
fn bench_assoc<A: Associator + Clone>(
    warm: &A,
    frames: &[ObservationFrame],
    iters: u64,
) -> Duration {
    let mut total = Duration::ZERO;
    let mut done = 0u64;
    while done < iters {
        let mut a = warm.clone();
        let n = ((iters - done) as usize).min(frames.len());
        let t0 = Instant::now();
        for f in &frames[..n] {
            a.step(f).expect("step");
        }
        total += t0.elapsed();
        done += n as u64;
    }
    total
}

fn warm_mht(map: StochasticMap, frames: &[ObservationFrame], p: TrackerParams) -> Mht {
    let mut m = Mht::new(map, p).expect("mht");
    for f in &frames[..WARMUP] {
        m.step(f).expect("warm-up");
    }
    m
}

fn warm_gnn(map: StochasticMap, frames: &[ObservationFrame], p: TrackerParams) -> Gnn {
    let mut m = Gnn::new(map, p).expect("gnn");
    for f in &frames[..WARMUP] {
        m.step(f).expect("warm-up");
    }
    m
}

fn fixtures(c: &mut Criterion) {
    let mut g = c.benchmark_group("mht_frame");
    g.measurement_time(Duration::from_secs(3)).sample_size(30);
    for (name, n_map) in [("in_view20_returns40", 20usize), ("map200_returns40", 200)] {
        let (map, frames, fov) = steady_state(1, n_map, 20, 20, WARMUP + FRAMES);
        let p = params(fov, 20);
        let warm = warm_mht(map.clone(), &frames, p);
        g.throughput(Throughput::Elements(40));
        g.bench_function(name, |b| {
            b.iter_custom(|it| bench_assoc(&warm, &frames[WARMUP..], it))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("gnn_frame");
    g.measurement_time(Duration::from_secs(3)).sample_size(30);
    for (name, n_map) in [("in_view20_returns40", 20usize), ("map200_returns40", 200)] {
        let (map, frames, fov) = steady_state(1, n_map, 20, 20, WARMUP + FRAMES);
        let p = params(fov, 20);
        let warm = warm_gnn(map, &frames, p);
        g.throughput(Throughput::Elements(40));
        g.bench_function(name, |b| {
            b.iter_custom(|it| bench_assoc(&warm, &frames[WARMUP..], it))
        });
    }
    g.finish();
}

fn scaling(c: &mut Criterion) {
    let mut g = c.benchmark_group("mht_map_size");
    g.measurement_time(Duration::from_secs(2)).sample_size(20);
    for n in [10usize, 20, 50, 100, 200, 500] {
        let (map, frames, fov) = steady_state(2, n, 20, 20, WARMUP + FRAMES);
        let warm = warm_mht(map, &frames, params(fov, 20));
        let returns = n.min(20) + 20;
        g.throughput(Throughput::Elements(returns as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter_custom(|it| bench_assoc(&warm, &frames[WARMUP..], it))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("mht_clutter");
    g.measurement_time(Duration::from_secs(2)).sample_size(20);
    for cl in [0usize, 10, 20, 40, 80] {
        let (map, frames, fov) = steady_state(3, 20, 20, cl, WARMUP + FRAMES);
        let warm = warm_mht(map, &frames, params(fov, cl));
        g.throughput(Throughput::Elements((20 + cl) as u64));
        g.bench_with_input(BenchmarkId::from_parameter(cl), &cl, |b, _| {
            b.iter_custom(|it| bench_assoc(&warm, &frames[WARMUP..], it))
        });
    }
    g.finish();
}

criterion_group!(benches, fixtures, scaling);
criterion_main!(benches);
