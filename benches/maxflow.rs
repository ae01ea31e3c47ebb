//! Max-flow and k-partition benchmarks (CPU).
//!
//! * `bk_grid/HxW`: Boykov–Kolmogorov on the `random_grid_network` instance (4-connected
//!   grid, U(0,1) n-links and t-links, seed 1); includes resetting the residuals.
//! * `partition_fast_size/HxW`: fast-mode partition of `random_grid_graph` (U(0,1)
//!   weights, seed 1) into k = 16 regions, min_region = 16.
//! * `partition_fast_k/k`: the 64×128 grid into k = 2 … 32 regions.
//! * `partition_fast_logpolar/64x128`: a synthetic foveated scene (64 rings × 128
//!   wedges, 12 obstacles) through the affinity graph, k = 16, min_region = 16
//!   (partition only; the graph build is timed separately as `affinity_build`).
//! * `partition_exact/HxW`: Gomory–Hu (Gusfield, n − 1 BK solves) + lightest-edge
//!   removal, k = 16 on small grids.
//!
//! Throughput is in nodes.
//!
//! `VIGIL_PARTITION_PROBE=REPS[:THREADS[:grid|logpolar[:noreuse]]] cargo bench --bench maxflow` skips
//! criterion and runs the k = 16 fast partition of the 64×128 random grid (or log-polar
//! scene) REPS times: per-run wall times, their median, the pass breakdown of the last
//! run ([`Partitioner::pass_stats`]) and a fingerprint of the partition (labels and cut
//! records) to compare builds; `noreuse` turns the derived sweeps off
//! ([`Partitioner::set_sweep_reuse`]). Small enough for `valgrind --tool=callgrind`.

use criterion::{black_box, criterion_group, BenchmarkId, Criterion, Throughput};
use std::time::Duration;
use vigil::vista::graph::{random_grid_graph, synthetic_sectors, AffinityGraph, AffinityParams};
use vigil::vista::maxflow::{random_grid_network, BkSolver};
use vigil::vista::partition::{PartitionMode, PartitionParams, Partitioner};

const SIZES: [(usize, usize); 3] = [(32, 64), (64, 128), (128, 256)];

fn fast(k: usize) -> PartitionParams {
    PartitionParams {
        k: Some(k),
        max_cut: None,
        min_region: 16,
        mode: PartitionMode::Fast,
    }
}

fn maxflow(c: &mut Criterion) {
    let mut g = c.benchmark_group("bk_grid");
    for (h, w) in SIZES {
        let net = random_grid_network(1, h, w);
        let mut bk = BkSolver::new();
        g.throughput(Throughput::Elements((h * w) as u64));
        g.bench_with_input(
            BenchmarkId::from_parameter(format!("{h}x{w}")),
            &net,
            |b, net| b.iter(|| black_box(bk.maxflow(net))),
        );
    }
    g.finish();
}

fn partition(c: &mut Criterion) {
    let mut g = c.benchmark_group("partition_fast_size");
    for (h, w) in SIZES {
        let graph = random_grid_graph(1, h, w);
        let mut p = Partitioner::new();
        g.throughput(Throughput::Elements((h * w) as u64));
        g.bench_with_input(
            BenchmarkId::from_parameter(format!("{h}x{w}")),
            &graph,
            |b, graph| b.iter(|| black_box(p.run(graph, &fast(16)).unwrap())),
        );
    }
    g.finish();

    let mut g = c.benchmark_group("partition_fast_k");
    let graph = random_grid_graph(1, 64, 128);
    g.throughput(Throughput::Elements(64 * 128));
    for k in [2usize, 4, 8, 16, 32] {
        let mut p = Partitioner::new();
        g.bench_with_input(BenchmarkId::from_parameter(k), &k, |b, &k| {
            b.iter(|| black_box(p.run(&graph, &fast(k)).unwrap()))
        });
    }
    g.finish();

    let mut g = c.benchmark_group("partition_fast_logpolar");
    let (i, d) = synthetic_sectors(64, 128, 12, 3);
    let ap = AffinityParams::default();
    g.throughput(Throughput::Elements(64 * 128));
    g.bench_function("affinity_build/64x128", |b| {
        b.iter(|| black_box(AffinityGraph::build(64, 128, &i, &d, &ap).unwrap()))
    });
    let ag = AffinityGraph::build(64, 128, &i, &d, &ap).unwrap();
    let mut p = Partitioner::new();
    g.bench_function("64x128", |b| {
        b.iter(|| black_box(p.run(&ag.graph, &fast(16)).unwrap()))
    });
    g.finish();

    let mut g = c.benchmark_group("partition_exact");
    for (h, w) in [(8usize, 16usize), (16, 32)] {
        let graph = random_grid_graph(1, h, w);
        let mut p = Partitioner::new();
        let params = PartitionParams {
            k: Some(16),
            max_cut: None,
            min_region: 1,
            mode: PartitionMode::Exact,
        };
        g.throughput(Throughput::Elements((h * w) as u64));
        g.bench_with_input(
            BenchmarkId::from_parameter(format!("{h}x{w}")),
            &graph,
            |b, graph| b.iter(|| black_box(p.run(graph, &params).unwrap())),
        );
    }
    g.finish();
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
}

/// FNV-1a over the labels and the cut records (value bits, s, t, sizes).
fn fingerprint(p: &vigil::vista::partition::Partition) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |x: u64| {
        for b in x.to_le_bytes() {
            h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    };
    p.labels.iter().for_each(|&l| eat(l as u64));
    for c in &p.cuts {
        for x in [
            c.value.to_bits(),
            c.s as u64,
            c.t as u64,
            c.sizes.0 as u64,
            c.sizes.1 as u64,
        ] {
            eat(x);
        }
    }
    h
}

fn probe(spec: &str) {
    let mut it = spec.split(':');
    let reps: usize = it.next().and_then(|r| r.parse().ok()).unwrap_or(5);
    let threads: usize = it.next().and_then(|r| r.parse().ok()).unwrap_or(1);
    let graph = match it.next().unwrap_or("grid") {
        "logpolar" => {
            let (i, d) = synthetic_sectors(64, 128, 12, 3);
            AffinityGraph::build(64, 128, &i, &d, &AffinityParams::default())
                .unwrap()
                .graph
        }
        _ => random_grid_graph(1, 64, 128),
    };
    let mut p = Partitioner::new();
    p.set_threads(threads);
    if it.next() == Some("noreuse") {
        p.set_sweep_reuse(false);
    }
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..reps.max(1) {
        let t0 = std::time::Instant::now();
        let out = p.run(&graph, &fast(16)).unwrap();
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        last = Some(out);
    }
    let last = last.expect("at least one run");
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    println!("times_ms {times:.2?}");
    println!("median_ms {:.3}", sorted[sorted.len() / 2]);
    println!("fingerprint {:016x}", fingerprint(&last));
    println!(
        "cut sizes {:?}",
        last.cuts.iter().map(|c| c.sizes).collect::<Vec<_>>()
    );
    println!("warm (used, fallbacks) {:?}", p.warm_counts());
    let st = p.pass_stats();
    println!(
        "candidates {} zero_cost {} dijkstra full (runs, settled) {:?} derived {:?}",
        st.candidates, st.zero_cost, st.dijkstra_full, st.dijkstra_reused
    );
    println!("bk solves (nodes, warm) {:?}", st.solves);
    println!("ms {:?}", st.ms);
}

criterion_group! {
    name = benches;
    config = config();
    targets = maxflow, partition
}

fn main() {
    if let Ok(spec) = std::env::var("VIGIL_PARTITION_PROBE") {
        probe(&spec);
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
