//! k-partition of an affinity graph by recursive minimum cut (Wu & Leahy 1993).
//!
//! Wu–Leahy: among all partitions into `k` parts, choose one that minimises the largest
//! max-flow `λ(u, v)` between nodes of different parts. With a Gomory–Hu tree (`λ(u, v)`
//! = lightest edge on the tree path) the optimum is obtained by removing the `k − 1`
//! lightest tree edges.
//!
//! # Modes
//! * [`PartitionMode::Exact`]: Gomory–Hu tree by Gusfield's algorithm (`n − 1`
//!   Boykov–Kolmogorov max-flows on the whole graph, no contraction), then tree edges are
//!   removed lightest first. Optimal for the Wu–Leahy criterion when `min_region ≤ 1`;
//!   cost grows like `n` max-flows, so it is meant for small graphs and as the oracle.
//! * [`PartitionMode::Fast`]: recursive bipartition. Every region carries a candidate
//!   split; the region whose candidate is cheapest is split next (the same
//!   lightest-first order as the exact mode). A region's candidate is a minimum s–t cut
//!   inside the region, with s and t chosen as follows:
//!   1. zero-cost split first: if the region falls apart into several components (edges
//!      of weight ≤ 10⁻¹² × the heaviest edge do not connect: affinities that underflowed),
//!      whole components are split off by one traversal; the recorded value is the exact
//!      (zero or negligible) crossing weight;
//!   2. otherwise the **farthest pair** in the dissimilarity metric `ℓ(e) = 1 / w_e`
//!      (so crossing a weak edge is long, moving through similar sectors is one unit per
//!      hop), found by a double sweep of Dijkstra: the farthest node `a` from the
//!      region's first node, then the farthest node `b` from `a`;
//!   3. **seed balls** enforce `min_region`: the `min_region` nodes nearest to `a` are
//!      tied to the source and the `min_region` nodes nearest to `b` (not already in a's
//!      ball; topped up with the nodes farthest from `a` if the ball cannot grow) to the
//!      sink by infinite t-links. Every cut then leaves at least `min_region` nodes on
//!      each side, so the minimum cut cannot slice off a tiny region.
//!
//! # Stopping rule
//! Splitting stops at the first of: `k` regions reached (`k` given); the cheapest
//! remaining cut exceeds `max_cut` (given); no region can be split without a part below
//! `min_region` nodes (or every region is a single node). At least one of `k` and
//! `max_cut` must be given. In exact mode a tree edge whose removal would leave a part
//! below `min_region` is skipped (it can never become admissible later, as parts only
//! shrink) and the next lightest is tried.
//!
//! # Speed **\[beyond\]**
//! * Warm-started cuts (Kohli–Torr): a region of ≥ 1024 nodes keeps the maximum flow of
//!   its candidate cut (per graph edge); a child that keeps ≥ 7/8 of it starts its own
//!   cut from that flow (reversed on the sink side), with the flow's imbalances as
//!   t-links ([`BkSolver::min_cut_sets_warm`]: the same minimum cuts). The warm cut is
//!   taken only when the minimum cut is unique ([`BkSolver::min_cut_is_unique`]), else
//!   the cut is solved again from zero flow, so the partitions are those of cold solves
//!   (tested against [`Partitioner::set_warm_start`]`(false)`). On the random grid,
//!   where each cut slices a small piece off a ~8000-node region, this halves the time.
//! * Derived sweeps: the child keeping the source seed `s` starts its sweep from `s`,
//!   as its parent's did, so (keeping ≥ half of a parent of ≥ 256 nodes) it keeps the
//!   parent's distance for every node whose shortest-path chain stays inside it and
//!   sweeps only the rest — the parent's shortest-path subtrees below the removed
//!   nodes — from them (`dijkstra_derived`): the same distances and
//!   settle order as a full sweep (tested against full sweeps, and against
//!   `set_warm_start(false)`, which also turns this off).
//! * A candidate's value is the weight of the region's edges crossing its cut, summed in
//!   node order (not the solver's flow sum, which differs in the last bits between a
//!   warm and a cold solve).
//! * Dijkstra sweeps use an indexed 4-ary heap with decrease-key (same settle order).
//! * Optionally ([`Partitioner::set_threads`], `VIGIL_PARTITION_THREADS=2`) a large
//!   region's flow network is built on a second thread while the sweeps run; off by
//!   default, as it was slower on the shared 2-core bench machine.

use crate::vista::graph::{AffinityGraph, AffinityParams, GraphError, WeightedGraph};
use crate::vista::maxflow::{BkSolver, FlowNetwork};

const NONE: u32 = u32::MAX;

/// Which algorithm partitions the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PartitionMode {
    /// Gomory–Hu tree (Gusfield) + lightest-edge removal: optimal, `n − 1` max-flows.
    Exact,
    /// Recursive bipartition with farthest-pair s/t and seed balls: real time.
    #[default]
    Fast,
}

/// Partition request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartitionParams {
    /// Number of regions wanted (`1 ≤ k ≤ n`), or `None` to rely on `max_cut`.
    pub k: Option<usize>,
    /// Do not make a cut whose value exceeds this (finite, ≥ 0), or `None`.
    pub max_cut: Option<f64>,
    /// Minimum number of nodes per region (0 is treated as 1).
    pub min_region: usize,
    /// Algorithm.
    pub mode: PartitionMode,
}

impl Default for PartitionParams {
    /// `k = 8`, no threshold, `min_region = 8`, fast mode.
    fn default() -> Self {
        Self {
            k: Some(8),
            max_cut: None,
            min_region: 8,
            mode: PartitionMode::Fast,
        }
    }
}

/// Why the partition stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopReason {
    /// `k` regions were reached.
    ReachedK,
    /// The cheapest remaining cut (`next_cut`) exceeds `max_cut`.
    MaxCutExceeded {
        /// Value of the cut that was not made.
        next_cut: f64,
    },
    /// Every remaining split would leave a part below `min_region` nodes.
    MinRegion,
    /// Every region is a single node.
    Exhausted,
}

/// One cut that was made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CutRecord {
    /// Cut value: the Gomory–Hu edge weight `λ(s, t)` (exact) or the s–t cut inside
    /// the region that was split (fast). Non-decreasing in exact mode.
    pub value: f64,
    /// A node on one side (exact: tree edge endpoint; fast: the source seed `a`).
    pub s: u32,
    /// A node on the other side.
    pub t: u32,
    /// Sizes of the two parts the cut created (at the time of the cut).
    pub sizes: (usize, usize),
}

/// Graph-level summary of one region.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RegionInfo {
    /// Number of nodes.
    pub size: usize,
    /// Smallest node index in the region (regions are numbered in increasing order of it).
    pub first_node: u32,
    /// Total weight of edges inside the region.
    pub internal_weight: f64,
    /// Total weight of edges leaving the region.
    pub boundary_weight: f64,
}

/// Result of a partition.
#[derive(Debug, Clone, PartialEq)]
pub struct Partition {
    /// Region label per node, `0..regions.len()`, numbered by smallest node index.
    pub labels: Vec<u32>,
    /// Per-region summary.
    pub regions: Vec<RegionInfo>,
    /// The cuts made, in order.
    pub cuts: Vec<CutRecord>,
    /// Why it stopped.
    pub stop: StopReason,
}

impl Partition {
    /// Number of regions.
    pub fn num_regions(&self) -> usize {
        self.regions.len()
    }

    /// Largest cut value made (0 with a single region): the Wu–Leahy cost in exact mode.
    pub fn max_cut_value(&self) -> f64 {
        self.cuts.iter().map(|c| c.value).fold(0.0, f64::max)
    }
}

/// Intensity and disparity statistics of one region.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RegionStats {
    /// Number of sectors.
    pub size: usize,
    /// Mean intensity.
    pub mean_intensity: f64,
    /// Sectors with a valid (non-NaN) disparity.
    pub disparity_count: usize,
    /// Mean of the valid disparities (NaN when there are none).
    pub disparity_mean: f64,
    /// Standard deviation (population) of the valid disparities (NaN when none).
    pub disparity_std: f64,
    /// Smallest valid disparity (NaN when none).
    pub disparity_min: f64,
    /// Largest valid disparity (NaN when none).
    pub disparity_max: f64,
}

/// Per-region intensity/disparity statistics for `labels` (as in [`Partition::labels`]).
/// `intensity` must be finite; `disparity` NaN = no valid disparity.
pub fn region_stats(
    labels: &[u32],
    intensity: &[f32],
    disparity: &[f32],
) -> Result<Vec<RegionStats>, GraphError> {
    let n = labels.len();
    for (field, s) in [("intensity", intensity), ("disparity", disparity)] {
        if s.len() != n {
            return Err(GraphError::LengthMismatch {
                field,
                len: s.len(),
                expected: n,
            });
        }
    }
    let r = labels.iter().map(|&l| l as usize + 1).max().unwrap_or(0);
    let mut acc = vec![
        (
            0usize,
            0.0f64,
            0usize,
            0.0f64,
            0.0f64,
            f64::INFINITY,
            f64::NEG_INFINITY
        );
        r
    ];
    for i in 0..n {
        let a = &mut acc[labels[i] as usize];
        let v = intensity[i] as f64;
        if !v.is_finite() {
            return Err(GraphError::NonFinite {
                field: "intensity",
                index: i,
                value: v,
            });
        }
        a.0 += 1;
        a.1 += v;
        let d = disparity[i] as f64;
        if !d.is_nan() {
            if d.is_infinite() {
                return Err(GraphError::NonFinite {
                    field: "disparity",
                    index: i,
                    value: d,
                });
            }
            a.2 += 1;
            a.3 += d;
            a.4 += d * d;
            a.5 = a.5.min(d);
            a.6 = a.6.max(d);
        }
    }
    Ok(acc
        .into_iter()
        .map(|(size, si, dc, sd, sdd, dmin, dmax)| {
            let (mean, std, lo, hi) = if dc > 0 {
                let m = sd / dc as f64;
                ((m), (sdd / dc as f64 - m * m).max(0.0).sqrt(), dmin, dmax)
            } else {
                (f64::NAN, f64::NAN, f64::NAN, f64::NAN)
            };
            RegionStats {
                size,
                mean_intensity: if size > 0 { si / size as f64 } else { f64::NAN },
                disparity_count: dc,
                disparity_mean: mean,
                disparity_std: std,
                disparity_min: lo,
                disparity_max: hi,
            }
        })
        .collect())
}

/// A Gomory–Hu (cut) tree: node `i ≠ 0` hangs below `parent[i]` with edge weight
/// `weight[i]` = `λ(i, parent[i])`, and removing that edge splits the nodes into the two
/// sides of a minimum `i`–`parent[i]` cut of the graph. Node 0 is the root.
#[derive(Debug, Clone, PartialEq)]
pub struct GomoryHuTree {
    /// Parent of each node (`u32::MAX` for the root 0).
    pub parent: Vec<u32>,
    /// Weight of the edge to the parent (0 for the root).
    pub weight: Vec<f64>,
}

impl GomoryHuTree {
    /// Gusfield's algorithm (1990): `n − 1` minimum cuts on the original graph, here by
    /// Boykov–Kolmogorov.
    pub fn build(g: &WeightedGraph) -> Self {
        let n = g.n();
        let net = FlowNetwork::from_undirected(g);
        let mut bk = BkSolver::new();
        let mut parent = vec![0u32; n];
        let mut weight = vec![0.0f64; n];
        if n > 0 {
            parent[0] = NONE;
        }
        let mut side = Vec::with_capacity(n);
        for s in 1..n {
            let t = parent[s] as usize;
            let f = bk
                .min_cut(&net, s, t)
                .expect("s != t and both in range by construction");
            bk.source_side(&mut side);
            weight[s] = f;
            for i in 0..n {
                if i != s && side[i] && parent[i] as usize == t {
                    parent[i] = s as u32;
                }
            }
            let pt = parent[t];
            if pt != NONE && side[pt as usize] {
                parent[s] = pt;
                parent[t] = s as u32;
                weight[s] = weight[t];
                weight[t] = f;
            }
        }
        // The root may have moved away from node 0; re-root the tree at 0.
        let mut tree = Self { parent, weight };
        tree.reroot(0);
        tree
    }

    fn reroot(&mut self, r: usize) {
        // Reverse the path from r to the current root.
        let mut prev = NONE;
        let mut prev_w = 0.0;
        let mut x = r as u32;
        while x != NONE {
            let next = self.parent[x as usize];
            let w = self.weight[x as usize];
            self.parent[x as usize] = prev;
            self.weight[x as usize] = prev_w;
            prev = x;
            prev_w = w;
            x = next;
        }
    }

    /// Number of nodes.
    pub fn n(&self) -> usize {
        self.parent.len()
    }

    /// `λ(u, v)`: the lightest edge on the tree path (∞ when `u == v`).
    pub fn min_cut_value(&self, u: usize, v: usize) -> f64 {
        // Mark the ancestors of u with the running minimum.
        let n = self.n();
        let mut best_u = vec![f64::NAN; n];
        let mut m = f64::INFINITY;
        let mut x = u as u32;
        while x != NONE {
            best_u[x as usize] = m;
            m = m.min(self.weight[x as usize]);
            x = self.parent[x as usize];
        }
        let mut m = f64::INFINITY;
        let mut x = v as u32;
        while x != NONE {
            if !best_u[x as usize].is_nan() {
                return m.min(best_u[x as usize]);
            }
            m = m.min(self.weight[x as usize]);
            x = self.parent[x as usize];
        }
        unreachable!("a tree is connected")
    }
}

/// Partition `g` (see the module docs). Convenience wrapper around [`Partitioner`].
pub fn partition(g: &WeightedGraph, params: &PartitionParams) -> Result<Partition, GraphError> {
    Partitioner::new().run(g, params)
}

/// Reusable scratch for repeated partitions (one per pipeline, reused across frames).
#[derive(Debug, Default)]
pub struct Partitioner {
    local: Vec<u32>,
    net: FlowNetwork,
    bk: BkSolver,
    dist: Vec<f64>,
    settled: Vec<bool>,
    order: Vec<u32>,
    order_a: Vec<u32>,
    heap: NodeHeap,
    in_ball: Vec<bool>,
    seeds_s: Vec<u32>,
    seeds_t: Vec<u32>,
    side: Vec<bool>,
    stack: Vec<u32>,
    /// Edges at or below this weight do not connect (component test).
    zero_eps: f64,
    /// Copy of `local` for the network-builder thread.
    local_copy: Vec<u32>,
    /// Warm-start residuals of the region being cut.
    w_rcap: Vec<f64>,
    /// Flow of each graph edge (from `u` to `v`) in the last cut of the region holding
    /// it (regions are disjoint, so one array serves every kept flow).
    gflow: Vec<f64>,
    /// Graph edge of each edge of `net` (in insertion order); the high bit marks an
    /// edge inserted as `v → u`.
    edge_ids: Vec<u32>,
    /// `edge_ids` for the network-builder thread.
    edge_ids_copy: Vec<u32>,
    /// Warm starts off (every cut solved from zero flow and every sweep run in full, as
    /// before).
    cold: bool,
    /// Warm starts whose cut was not unique, solved again from zero flow.
    fallbacks: usize,
    /// Warm starts whose unique cut was taken.
    warm_used: usize,
    /// Threads (None: `VIGIL_PARTITION_THREADS`, see [`parallel_threads`]).
    threads: Option<usize>,
    /// Work and time per pass of the last fast run.
    stats: PassStats,
    /// Dijkstra predecessor (local id) of each settled node of the last sweep.
    pred: Vec<u32>,
    /// `dist` and `pred` of the full sweep from a (kept beside `order_a`).
    dist_a: Vec<f64>,
    pred_a: Vec<u32>,
    /// A relaxation of the last sweep did not increase the distance (rounding absorbed
    /// the edge length): its order may then differ from `(distance, node)` order, and
    /// the sweep is neither kept nor derived.
    absorbed: bool,
    /// Distance from the source seed `a` (and the predecessor, global id) of each node
    /// in the last sweep of the region holding it, for [`Split::sweep`].
    gdist: Vec<f64>,
    gpred: Vec<u32>,
    /// Scratch of the derived sweep: nodes whose distance was kept, in order.
    kept: Vec<u32>,
    /// The last full sweep from a had no absorbed relaxation (it may be kept).
    sweep_ok: bool,
    /// Derived sweeps off (bench A/B; see [`Partitioner::set_sweep_reuse`]).
    no_reuse: bool,
    /// Scratch of [`build_region_network`]: the region's edges (local ids, weight).
    region_edges: Vec<(u32, u32, f64)>,
}

/// Work and wall time per pass of the last fast-mode [`Partitioner::run`]
/// ([`Partitioner::pass_stats`]), for the bench's breakdown.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PassStats {
    /// Candidate splits computed (regions of at least `2 · min_region` nodes examined).
    pub candidates: usize,
    /// Candidates that were zero-cost splits (components; no sweep, no max-flow).
    pub zero_cost: usize,
    /// Full Dijkstra sweeps run and the nodes they settled.
    pub dijkstra_full: (usize, usize),
    /// Sweeps derived from the parent's sweep (kept distances) and the nodes they had to
    /// settle again.
    pub dijkstra_reused: (usize, usize),
    /// Boykov–Kolmogorov solves: region nodes and whether warm-started, in order.
    pub solves: Vec<(usize, bool)>,
    /// Milliseconds in the component test, the sweeps (incl. seed balls), building the
    /// flow networks, the max-flow solves (incl. the uniqueness test) and the rest of
    /// the cut bookkeeping (value, sides, kept flow).
    pub ms: PassMs,
}

/// Milliseconds per pass (see [`PassStats::ms`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PassMs {
    /// Zero-cost component test.
    pub components: f64,
    /// Dijkstra sweeps and seed balls.
    pub sweeps: f64,
    /// Region flow networks (with two threads: the wait for the builder).
    pub network: f64,
    /// Max-flow solves and the uniqueness test.
    pub flow: f64,
    /// Cut value, sides, kept flow.
    pub rest: f64,
}

fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Regions of at least this many nodes keep the flow of their candidate cut, and their
/// children start their own cut from it (see [`Partitioner::set_warm_start`]).
const WARM_MIN_NODES: usize = 1024;

/// Marks a candidate whose maximum flow is kept in `Partitioner::gflow` (its region's
/// edges) for warm-starting the children's cuts.
#[derive(Debug, Clone, Copy)]
struct WarmFlow;

/// High bit of an `edge_ids` entry: the network edge runs `v → u` of the graph edge.
const REVERSED: u32 = 1 << 31;

/// Regions of at least this many nodes build their flow network on a second thread
/// while the Dijkstra sweeps run (below it, a thread costs more than it saves).
const OVERLAP_MIN_NODES: usize = 1024;

/// Threads the partition may use: 1 (never spawn), or `VIGIL_PARTITION_THREADS` when
/// set (≥ 2 builds large regions' networks beside the sweeps; capped by
/// `std::thread::available_parallelism`). Read once. Off by default: on the shared
/// 2-core bench machine (load 8–12) the second thread made the random-grid partition
/// 15–30 % slower, not faster; the results are the same either way.
fn parallel_threads() -> usize {
    static N: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *N.get_or_init(|| {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        std::env::var("VIGIL_PARTITION_THREADS")
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
            .filter(|&n| n >= 1)
            .map_or(1, |n| n.min(cores))
    })
}

/// The flow network of a region's induced subgraph (local ids from `local`, each
/// undirected edge once, in the order of `nodes` and their adjacency), and the graph
/// edge of each network edge in `edge_ids` (see [`REVERSED`]).
///
/// One walk over the adjacency collects the edges into `edges` (scratch); the network
/// is filled from that list (the same edges in the same order as walking the adjacency
/// again, so the same arcs).
fn build_region_network(
    net: &mut FlowNetwork,
    edge_ids: &mut Vec<u32>,
    edges: &mut Vec<(u32, u32, f64)>,
    g: &WeightedGraph,
    nodes: &[u32],
    local: &[u32],
) {
    edges.clear();
    edge_ids.clear();
    let ge = g.edges();
    for (li, &x) in nodes.iter().enumerate() {
        for ad in g.neighbours(x as usize) {
            let lj = local[ad.node as usize];
            if lj != NONE && (li as u32) < lj {
                edges.push((li as u32, lj, ad.w));
                let rev = if ge[ad.edge as usize].u == x {
                    0
                } else {
                    REVERSED
                };
                edge_ids.push(ad.edge | rev);
            }
        }
    }
    net.rebuild_undirected(nodes.len(), edges.iter().copied());
}

/// Indexed 4-ary min-heap of nodes keyed by `(distance bits, node)` as one `u128`
/// (bits of a non-negative f64 keep the numeric order), with decrease-key: each node is
/// in the heap at most once, so a sweep pops every node once. Pops come in the same
/// `(distance, node)` order as a lazy binary heap's valid entries.
#[derive(Debug, Default)]
struct NodeHeap {
    items: Vec<u128>,
    /// Node → index in `items`, or NONE.
    pos: Vec<u32>,
}

impl NodeHeap {
    fn reset(&mut self, n: usize) {
        for &it in &self.items {
            self.pos[(it as u32) as usize] = NONE;
        }
        self.items.clear();
        if self.pos.len() < n {
            self.pos.resize(n, NONE);
        }
    }

    #[inline]
    fn key(dist: f64, node: u32) -> u128 {
        ((dist.to_bits() as u128) << 32) | node as u128
    }

    /// Insert `node` or lower its key (the new key must not be larger).
    #[inline]
    fn push_or_decrease(&mut self, dist: f64, node: u32) {
        let k = Self::key(dist, node);
        let mut i = match self.pos[node as usize] {
            NONE => {
                self.items.push(k);
                self.items.len() - 1
            }
            p => p as usize,
        };
        while i > 0 {
            let parent = (i - 1) / 4;
            let pk = self.items[parent];
            if pk <= k {
                break;
            }
            self.items[i] = pk;
            self.pos[(pk as u32) as usize] = i as u32;
            i = parent;
        }
        self.items[i] = k;
        self.pos[node as usize] = i as u32;
    }

    #[inline]
    fn pop(&mut self) -> Option<(f64, u32)> {
        let top = *self.items.first()?;
        self.pos[(top as u32) as usize] = NONE;
        let last = self.items.pop().expect("non-empty");
        let n = self.items.len();
        if n > 0 {
            let mut i = 0;
            loop {
                let c = 4 * i + 1;
                if c >= n {
                    break;
                }
                let mut best = c;
                let mut bk = self.items[c];
                for j in c + 1..(c + 4).min(n) {
                    if self.items[j] < bk {
                        bk = self.items[j];
                        best = j;
                    }
                }
                if bk >= last {
                    break;
                }
                self.items[i] = bk;
                self.pos[(bk as u32) as usize] = i as u32;
                i = best;
            }
            self.items[i] = last;
            self.pos[(last as u32) as usize] = i as u32;
        }
        Some((f64::from_bits((top >> 32) as u64), top as u32))
    }
}

/// A candidate split of one region: nodes (global ids) of the source side.
#[derive(Debug, Clone)]
struct Split {
    value: f64,
    s: u32,
    t: u32,
    side_a: Vec<u32>,
    /// The cut's flow, for regions of at least [`WARM_MIN_NODES`] nodes.
    flow: Option<Box<WarmFlow>>,
    /// The region's full sweep from `s` (settled nodes, global ids, in order; distances
    /// and predecessors in `Partitioner::gdist` / `gpred`), for regions of at least
    /// [`REUSE_MIN_NODES`] nodes: the source-side child, which starts its own sweep
    /// from `s`, derives it from this one.
    sweep: Option<Vec<u32>>,
}

/// Regions of at least this many nodes keep their sweep from the source seed for the
/// source-side child (see [`Partitioner::dijkstra_derived`]).
const REUSE_MIN_NODES: usize = 256;

fn validate(g: &WeightedGraph, p: &PartitionParams) -> Result<(), GraphError> {
    let n = g.n();
    if n == 0 {
        return Err(GraphError::Empty {
            what: "partition of a graph with 0 nodes".into(),
        });
    }
    if p.k.is_none() && p.max_cut.is_none() {
        return Err(GraphError::NoStoppingRule);
    }
    if let Some(k) = p.k {
        if k == 0 {
            return Err(GraphError::InvalidParameter {
                field: "k",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        if k > n {
            return Err(GraphError::TooManyRegions { k, n });
        }
    }
    if let Some(c) = p.max_cut {
        if !(c.is_finite() && c >= 0.0) {
            return Err(GraphError::InvalidParameter {
                field: "max_cut",
                value: c,
                reason: "must be finite and ≥ 0",
            });
        }
    }
    Ok(())
}

/// Label per node → renumbered labels (by first node) + region summaries.
fn finish(g: &WeightedGraph, raw: &[u32], cuts: Vec<CutRecord>, stop: StopReason) -> Partition {
    let n = g.n();
    let mut map = vec![NONE; n];
    let mut labels = vec![0u32; n];
    let mut regions: Vec<RegionInfo> = Vec::new();
    for i in 0..n {
        let r = raw[i] as usize;
        if map[r] == NONE {
            map[r] = regions.len() as u32;
            regions.push(RegionInfo {
                first_node: i as u32,
                ..Default::default()
            });
        }
        labels[i] = map[r];
        regions[map[r] as usize].size += 1;
    }
    for e in g.edges() {
        let (a, b) = (labels[e.u as usize] as usize, labels[e.v as usize] as usize);
        if a == b {
            regions[a].internal_weight += e.w;
        } else {
            regions[a].boundary_weight += e.w;
            regions[b].boundary_weight += e.w;
        }
    }
    Partition {
        labels,
        regions,
        cuts,
        stop,
    }
}

impl Partitioner {
    /// Empty scratch.
    pub fn new() -> Self {
        Self::default()
    }

    /// Warm starts on (the default) or off. On, a region's candidate cut starts from
    /// the maximum flow of its parent's cut (regions of ≥ 1024 nodes; the cut is kept
    /// only when it is the unique minimum cut, else solved again from zero flow), and
    /// the source-side child derives its first sweep from its parent's (regions of
    /// ≥ 256 nodes; the same distances and order), so the partitions are those of cold
    /// solves; off, every cut starts from zero flow and every sweep runs in full.
    pub fn set_warm_start(&mut self, on: bool) {
        self.cold = !on;
    }

    /// Threads to use (1: one thread; 2: large regions build their flow network on a
    /// second thread while the sweeps run). Default: `VIGIL_PARTITION_THREADS`, else 1.
    /// The partitions do not depend on it.
    pub fn set_threads(&mut self, n: usize) {
        self.threads = Some(n.max(1));
    }

    /// Warm-started cuts taken and warm starts solved again (cut not unique) so far.
    pub fn warm_counts(&self) -> (usize, usize) {
        (self.warm_used, self.fallbacks)
    }

    /// Derived sweeps on (the default) or off, warm-started cuts unchanged: for the
    /// bench's same-run A/B (the partitions do not depend on it).
    #[doc(hidden)]
    pub fn set_sweep_reuse(&mut self, on: bool) {
        self.no_reuse = !on;
    }

    /// Work and time per pass of the last fast-mode run.
    pub fn pass_stats(&self) -> &PassStats {
        &self.stats
    }

    /// Partition `g` according to `params`.
    pub fn run(
        &mut self,
        g: &WeightedGraph,
        params: &PartitionParams,
    ) -> Result<Partition, GraphError> {
        validate(g, params)?;
        match params.mode {
            PartitionMode::Exact => Ok(self.exact(g, params)),
            PartitionMode::Fast => Ok(self.fast(g, params)),
        }
    }

    fn exact(&mut self, g: &WeightedGraph, p: &PartitionParams) -> Partition {
        let n = g.n();
        let tree = GomoryHuTree::build(g);
        let min_region = p.min_region.max(1);
        // Tree adjacency.
        let mut tadj: Vec<Vec<(u32, u32)>> = vec![Vec::new(); n]; // (neighbour, tree edge id = child)
        for i in 1..n {
            let q = tree.parent[i] as usize;
            tadj[i].push((q as u32, i as u32));
            tadj[q].push((i as u32, i as u32));
        }
        let mut order: Vec<usize> = (1..n).collect();
        order.sort_by(|&a, &b| tree.weight[a].total_cmp(&tree.weight[b]).then(a.cmp(&b)));
        let mut removed = vec![false; n];
        let mut cuts = Vec::new();
        let mut regions = 1usize;
        let mut skipped = false;
        let mut stop = StopReason::Exhausted;
        let mut mark = vec![false; n];
        for &c in &order {
            if p.k.is_some_and(|k| regions >= k) {
                stop = StopReason::ReachedK;
                break;
            }
            let w = tree.weight[c];
            if let Some(mc) = p.max_cut {
                if w > mc {
                    stop = StopReason::MaxCutExceeded { next_cut: w };
                    break;
                }
            }
            // Sizes of the two sides if edge (c, parent c) is removed.
            let q = tree.parent[c] as usize;
            removed[c] = true;
            let sa = self.tree_component(&tadj, &removed, c, &mut mark);
            let sb = self.tree_component(&tadj, &removed, q, &mut mark);
            if sa >= min_region && sb >= min_region {
                regions += 1;
                cuts.push(CutRecord {
                    value: w,
                    s: c as u32,
                    t: q as u32,
                    sizes: (sa, sb),
                });
            } else {
                removed[c] = false;
                skipped = true;
            }
        }
        if stop == StopReason::Exhausted {
            if p.k.is_some_and(|k| regions >= k) {
                stop = StopReason::ReachedK;
            } else if skipped {
                stop = StopReason::MinRegion;
            }
        }
        // Components of the forest.
        let mut raw = vec![NONE; n];
        for r in 0..n {
            if raw[r] != NONE {
                continue;
            }
            raw[r] = r as u32;
            self.stack.clear();
            self.stack.push(r as u32);
            while let Some(x) = self.stack.pop() {
                for &(y, e) in &tadj[x as usize] {
                    if !removed[e as usize] && raw[y as usize] == NONE {
                        raw[y as usize] = r as u32;
                        self.stack.push(y);
                    }
                }
            }
        }
        finish(g, &raw, cuts, stop)
    }

    /// Size of the tree component of `start` (ignoring removed edges). `mark` is left
    /// all-false afterwards.
    fn tree_component(
        &mut self,
        tadj: &[Vec<(u32, u32)>],
        removed: &[bool],
        start: usize,
        mark: &mut [bool],
    ) -> usize {
        self.stack.clear();
        self.order.clear();
        self.stack.push(start as u32);
        mark[start] = true;
        while let Some(x) = self.stack.pop() {
            self.order.push(x);
            for &(y, e) in &tadj[x as usize] {
                if !removed[e as usize] && !mark[y as usize] {
                    mark[y as usize] = true;
                    self.stack.push(y);
                }
            }
        }
        for &x in &self.order {
            mark[x as usize] = false;
        }
        self.order.len()
    }

    fn fast(&mut self, g: &WeightedGraph, p: &PartitionParams) -> Partition {
        let n = g.n();
        let min_region = p.min_region.max(1);
        self.stats = PassStats::default();
        self.zero_eps = 1e-12 * g.edges().iter().map(|e| e.w).fold(0.0, f64::max);
        self.local.clear();
        self.local.resize(n, NONE);
        self.gdist.clear();
        self.gdist.resize(n, f64::INFINITY);
        self.gpred.clear();
        self.gpred.resize(n, NONE);
        if !self.cold {
            self.gflow.clear();
            self.gflow.resize(g.edges().len(), 0.0);
        }
        let mut regions: Vec<Vec<u32>> = vec![(0..n as u32).collect()];
        let mut cand: Vec<Option<Split>> =
            vec![self.candidate(g, &regions[0], min_region, None, None)];
        let mut cuts = Vec::new();
        let stop;
        loop {
            if p.k.is_some_and(|k| regions.len() >= k) {
                stop = StopReason::ReachedK;
                break;
            }
            let best = cand
                .iter()
                .enumerate()
                .filter_map(|(i, c)| c.as_ref().map(|c| (i, c.value)))
                .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            let Some((r, value)) = best else {
                stop = if regions.iter().all(|r| r.len() == 1) {
                    StopReason::Exhausted
                } else {
                    StopReason::MinRegion
                };
                break;
            };
            if let Some(mc) = p.max_cut {
                if value > mc {
                    stop = StopReason::MaxCutExceeded { next_cut: value };
                    break;
                }
            }
            let mut split = cand[r].take().expect("chosen candidate exists");
            let flow = split.flow.take();
            let sweep = split.sweep.take();
            // Side A = split.side_a; side B = the rest of region r.
            let nodes = std::mem::take(&mut regions[r]);
            for &x in &split.side_a {
                self.local[x as usize] = 0;
            }
            let b: Vec<u32> = nodes
                .iter()
                .copied()
                .filter(|&x| self.local[x as usize] == NONE)
                .collect();
            for &x in &split.side_a {
                self.local[x as usize] = NONE;
            }
            let mut a = split.side_a;
            a.sort_unstable();
            cuts.push(CutRecord {
                value: split.value,
                s: split.s,
                t: split.t,
                sizes: (a.len(), b.len()),
            });
            // Children inherit their far endpoint as the start of their own sweep; no
            // candidates are needed once k regions exist.
            let done = p.k.is_some_and(|k| regions.len() + 1 >= k);
            // The parent's flow warm-starts each child's cut: as it is on the source
            // side, reversed on the sink side (so the child's source ball, inherited
            // from the parent's seed on that side, is where the flow comes from).
            // Only a child that keeps most of its parent (a small piece cut off, as on
            // unstructured graphs) gains: the flow is then nearly a maximum flow for
            // it. After a split into two large parts the excess left along the long
            // old cut costs more to move than a cold solve (measured on log-polar
            // scenes), so those children start from zero flow.
            let keeps_most = |c: &[u32]| 8 * c.len() >= 7 * nodes.len();
            let fl = flow.as_deref();
            let fa = fl.filter(|_| keeps_most(&a)).map(|f| (f, false));
            let fb = fl.filter(|_| keeps_most(&b)).map(|f| (f, true));
            cand[r] = if done {
                None
            } else {
                // The child keeping the source seed starts its sweep where the parent's
                // did: it derives it when it keeps at least half of the parent.
                let sweep = sweep.as_deref().filter(|_| 2 * a.len() >= nodes.len());
                self.candidate(g, &a, min_region, Some((split.s, sweep)), fa)
            };
            let cb = if done {
                None
            } else {
                self.candidate(g, &b, min_region, Some((split.t, None)), fb)
            };
            regions[r] = a;
            cand.push(cb);
            regions.push(b);
        }
        let mut raw = vec![0u32; n];
        for (r, nodes) in regions.iter().enumerate() {
            for &x in nodes {
                raw[x as usize] = r as u32;
            }
        }
        // Regions are numbered by first node in `finish`; make raw labels consistent.
        finish(g, &raw, cuts, stop)
    }

    /// The candidate split of a region (nodes sorted ascending, global ids), or None if
    /// no split leaves `min_region` nodes on both sides.
    fn candidate(
        &mut self,
        g: &WeightedGraph,
        nodes: &[u32],
        min_region: usize,
        start: Option<(u32, Option<&[u32]>)>,
        warm: Option<(&WarmFlow, bool)>,
    ) -> Option<Split> {
        let nr = nodes.len();
        if nr < 2 * min_region || nr < 2 {
            return None;
        }
        for (li, &x) in nodes.iter().enumerate() {
            self.local[x as usize] = li as u32;
        }
        let start = start
            .map(|(x, prev)| (self.local[x as usize], prev))
            .filter(|&(l, _)| l != NONE);
        let warm = warm.filter(|_| !self.cold && nr >= WARM_MIN_NODES);
        self.stats.candidates += 1;
        let out = self.candidate_inner(g, nodes, min_region, start, warm);
        for &x in nodes {
            self.local[x as usize] = NONE;
        }
        out
    }

    fn candidate_inner(
        &mut self,
        g: &WeightedGraph,
        nodes: &[u32],
        min_region: usize,
        start: Option<(u32, Option<&[u32]>)>,
        warm: Option<(&WarmFlow, bool)>,
    ) -> Option<Split> {
        let nr = nodes.len();
        // 1. Components over non-negligible edges (zero-cost split).
        let t0 = std::time::Instant::now();
        let zero = self.zero_cost_split(g, nodes, min_region);
        self.stats.ms.components += ms_since(t0);
        if let Some(side) = zero {
            self.stats.zero_cost += 1;
            return Some(side);
        }
        // The region's flow network does not depend on the seeds: on a large region it
        // is built on a second thread while the sweeps run (same network either way).
        let threads = self.threads.unwrap_or_else(parallel_threads);
        let overlap = nr >= OVERLAP_MIN_NODES && threads > 1;
        if !overlap {
            return self.candidate_sweeps(g, nodes, min_region, start, warm);
        }
        let mut net = std::mem::take(&mut self.net);
        let mut ids = std::mem::take(&mut self.edge_ids_copy);
        let mut local = std::mem::take(&mut self.local_copy);
        let mut edges = std::mem::take(&mut self.region_edges);
        local.clear();
        local.extend_from_slice(&self.local);
        let (out, net, local, ids) = std::thread::scope(|sc| {
            let h = sc.spawn(move || {
                build_region_network(&mut net, &mut ids, &mut edges, g, nodes, &local);
                (net, local, (ids, edges))
            });
            // The sweeps only; the cut waits for the network.
            let t0 = std::time::Instant::now();
            let pre = self.sweeps(g, nodes, min_region, start);
            self.stats.ms.sweeps += ms_since(t0);
            let t0 = std::time::Instant::now();
            let (net, local, ids) = h.join().expect("network builder thread");
            self.stats.ms.network += ms_since(t0);
            (pre, net, local, ids)
        });
        let (ids, edges) = ids;
        self.net = net;
        self.local_copy = local;
        self.region_edges = edges;
        self.edge_ids_copy = std::mem::replace(&mut self.edge_ids, ids);
        let (a, b) = out?;
        self.cut_between_balls(g, nodes, min_region, a, b, warm)
    }

    /// [`Self::candidate_inner`] after the zero-cost test, on one thread: the sweeps,
    /// the network, the cut.
    fn candidate_sweeps(
        &mut self,
        g: &WeightedGraph,
        nodes: &[u32],
        min_region: usize,
        start: Option<(u32, Option<&[u32]>)>,
        warm: Option<(&WarmFlow, bool)>,
    ) -> Option<Split> {
        let t0 = std::time::Instant::now();
        let ab = self.sweeps(g, nodes, min_region, start);
        self.stats.ms.sweeps += ms_since(t0);
        let (a, b) = ab?;
        let t0 = std::time::Instant::now();
        build_region_network(
            &mut self.net,
            &mut self.edge_ids,
            &mut self.region_edges,
            g,
            nodes,
            &self.local,
        );
        self.stats.ms.network += ms_since(t0);
        self.cut_between_balls(g, nodes, min_region, a, b, warm)
    }

    /// Steps 2 (farthest pair) and the seed balls of step 3: fills `seeds_s`,
    /// `seeds_t`; returns the pair (a, b) in local ids, or None when the region cannot
    /// be split.
    fn sweeps(
        &mut self,
        g: &WeightedGraph,
        nodes: &[u32],
        min_region: usize,
        start: Option<(u32, Option<&[u32]>)>,
    ) -> Option<(u32, u32)> {
        let nr = nodes.len();
        // 2. Double sweep for the farthest pair (a, b): the last settled node of a
        //    Dijkstra run is a farthest one (ties: highest index). A child region
        //    starts from the endpoint it inherited (already peripheral): one sweep,
        //    derived from the parent's when the parent swept from the same node.
        let a = match start {
            Some((a, Some(prev))) => {
                self.dijkstra_derived(g, nodes, a, prev);
                a
            }
            Some((a, None)) => {
                self.dijkstra(g, nodes, a, false, usize::MAX);
                a
            }
            None => {
                self.dijkstra(g, nodes, 0, false, usize::MAX);
                let a = *self.order.last().expect("the source is settled");
                self.dijkstra(g, nodes, a, false, usize::MAX);
                a
            }
        };
        self.sweep_ok = !self.absorbed;
        let b = *self.order.last().expect("the source is settled");
        if a == b {
            return None;
        }
        // Seed ball of a: the first `min_region` settled nodes from a.
        self.in_ball.clear();
        self.in_ball.resize(nr, false);
        self.seeds_s.clear();
        for &x in self.order.iter().take(min_region) {
            self.in_ball[x as usize] = true;
            self.seeds_s.push(x);
        }
        if self.in_ball[b as usize] {
            return None; // a's component holds at most min_region nodes
        }
        std::mem::swap(&mut self.order, &mut self.order_a);
        std::mem::swap(&mut self.dist, &mut self.dist_a);
        std::mem::swap(&mut self.pred, &mut self.pred_a);
        // Seed ball of b avoiding a's ball, topped up with the nodes farthest from a.
        self.dijkstra(g, nodes, b, true, min_region);
        self.seeds_t.clear();
        for &x in self.order.iter().take(min_region) {
            self.seeds_t.push(x);
        }
        for &x in &self.seeds_t {
            self.in_ball[x as usize] = true;
        }
        for &x in self.order_a.iter().rev() {
            if self.seeds_t.len() >= min_region {
                break;
            }
            if !self.in_ball[x as usize] {
                self.in_ball[x as usize] = true;
                self.seeds_t.push(x);
            }
        }
        Some((a, b))
    }

    /// Step 3: the minimum cut between the seed balls on the region's network (built
    /// into `net`).
    ///
    /// With `warm` (the parent region's flow, reversed or not) the solve starts from
    /// that flow ([`BkSolver::min_cut_sets_warm`]); its cut is taken only when the
    /// minimum cut is unique, which makes it the cut a solve from zero flow returns.
    /// Otherwise the cut is solved again from zero flow. The value is the weight of
    /// the region's edges crossing the cut, summed in node order (the same for both).
    fn cut_between_balls(
        &mut self,
        g: &WeightedGraph,
        nodes: &[u32],
        min_region: usize,
        a: u32,
        b: u32,
        warm: Option<(&WarmFlow, bool)>,
    ) -> Option<Split> {
        let nr = nodes.len();
        let t0 = std::time::Instant::now();
        let mut solved = false;
        if let Some((_, reverse)) = warm {
            self.warm_residuals(reverse);
            self.bk
                .min_cut_sets_warm(&self.net, &self.seeds_s, &self.seeds_t, &self.w_rcap)
                .expect("seed sets are non-empty, disjoint and in range");
            solved = self.bk.min_cut_is_unique(&self.net);
            self.stats.solves.push((nr, true));
            if solved {
                self.warm_used += 1;
            } else {
                self.fallbacks += 1;
            }
        }
        if !solved {
            self.bk
                .min_cut_sets(&self.net, &self.seeds_s, &self.seeds_t)
                .expect("seed sets are non-empty, disjoint and in range");
            self.stats.solves.push((nr, false));
        }
        self.stats.ms.flow += ms_since(t0);
        let t0 = std::time::Instant::now();
        self.bk.source_side(&mut self.side);
        let na = self.side.iter().filter(|&&x| x).count();
        if na < min_region || nr - na < min_region {
            return None; // only possible when a disconnected region starves a seed ball
        }
        let mut value = 0.0;
        for (li, &x) in nodes.iter().enumerate() {
            if !self.side[li] {
                continue;
            }
            for ad in g.neighbours(x as usize) {
                let lj = self.local[ad.node as usize];
                if lj != NONE && !self.side[lj as usize] {
                    value += ad.w;
                }
            }
        }
        let side_a = (0..nr)
            .filter(|&li| self.side[li])
            .map(|li| nodes[li])
            .collect();
        let flow = (!self.cold && nr >= WARM_MIN_NODES).then(|| {
            for (k, &id) in self.edge_ids.iter().enumerate() {
                let a = self.net.edge_arc(k);
                let f = self.net.cap(a) - self.bk.residual(a);
                self.gflow[(id & !REVERSED) as usize] = if id & REVERSED == 0 { f } else { -f };
            }
            Box::new(WarmFlow)
        });
        let sweep = (!self.cold && !self.no_reuse && nr >= REUSE_MIN_NODES && self.sweep_ok)
            .then(|| self.keep_sweep(nodes));
        self.stats.ms.rest += ms_since(t0);
        Some(Split {
            value,
            s: nodes[a as usize],
            t: nodes[b as usize],
            side_a,
            flow,
            sweep,
        })
    }

    /// The sweep from a (`order_a`, `dist_a`, `pred_a`) in global ids, for
    /// [`Split::sweep`]: distances and predecessors into `gdist` / `gpred`.
    fn keep_sweep(&mut self, nodes: &[u32]) -> Vec<u32> {
        for &li in &self.order_a {
            let x = nodes[li as usize] as usize;
            let p = self.pred_a[li as usize];
            self.gdist[x] = self.dist_a[li as usize];
            self.gpred[x] = if p == NONE { NONE } else { nodes[p as usize] };
        }
        self.order_a.iter().map(|&li| nodes[li as usize]).collect()
    }

    /// Residuals of `self.net` from the parent's flow kept in `gflow` (reversed when
    /// `reverse`); each pair (arc, sister) stays consistent and within capacity, so it
    /// is a flow.
    fn warm_residuals(&mut self, reverse: bool) {
        let net = &self.net;
        self.w_rcap.clear();
        self.w_rcap.resize(net.num_arcs(), 0.0);
        for (k, &id) in self.edge_ids.iter().enumerate() {
            let a = net.edge_arc(k);
            let sa = net.sister(a);
            let f = self.gflow[(id & !REVERSED) as usize];
            let f = if (id & REVERSED != 0) != reverse {
                -f
            } else {
                f
            };
            let total = net.cap(a) + net.cap(sa);
            let r = (net.cap(a) - f).clamp(0.0, total);
            self.w_rcap[a] = r;
            self.w_rcap[sa] = total - r;
        }
    }

    /// If the region is disconnected over edges with `w > zero_eps` (10⁻¹² of the
    /// heaviest edge: affinities that underflowed to nothing), a split along the
    /// components with both sides ≥ `min_region`: side A = whole components in discovery
    /// order until A reaches `min_region`. Its value is the exact weight crossing (0 or
    /// negligible), and it costs one traversal instead of Dijkstra + max-flow.
    fn zero_cost_split(
        &mut self,
        g: &WeightedGraph,
        nodes: &[u32],
        min_region: usize,
    ) -> Option<Split> {
        let nr = nodes.len();
        self.settled.clear();
        self.settled.resize(nr, false);
        let mut a_nodes: Vec<u32> = Vec::new();
        let mut comps = 0;
        let mut first_other = NONE;
        for start in 0..nr {
            if self.settled[start] {
                continue;
            }
            comps += 1;
            if a_nodes.len() >= min_region {
                // A is complete; the remaining nodes form B.
                first_other = start as u32;
                break;
            }
            self.stack.clear();
            self.stack.push(start as u32);
            self.settled[start] = true;
            while let Some(x) = self.stack.pop() {
                a_nodes.push(x);
                for ad in g.neighbours(nodes[x as usize] as usize) {
                    let lj = self.local[ad.node as usize];
                    if lj != NONE && ad.w > self.zero_eps && !self.settled[lj as usize] {
                        self.settled[lj as usize] = true;
                        self.stack.push(lj);
                    }
                }
            }
        }
        if comps < 2 || first_other == NONE || nr - a_nodes.len() < min_region {
            return None;
        }
        let s = a_nodes[0];
        // Exact crossing weight: A's nodes are the `settled` ones reached before
        // `first_other` (discovery stopped there).
        let mut value = 0.0;
        self.in_ball.clear();
        self.in_ball.resize(nr, false);
        for &li in &a_nodes {
            self.in_ball[li as usize] = true;
        }
        for &li in &a_nodes {
            for ad in g.neighbours(nodes[li as usize] as usize) {
                let lj = self.local[ad.node as usize];
                if lj != NONE && !self.in_ball[lj as usize] {
                    value += ad.w;
                }
            }
        }
        Some(Split {
            value,
            s: nodes[s as usize],
            t: nodes[first_other as usize],
            side_a: a_nodes.iter().map(|&li| nodes[li as usize]).collect(),
            flow: None,
            sweep: None,
        })
    }

    /// Relaxes the arcs of graph node `around` (local id `node`, settled at distance `d`):
    /// unsettled neighbours in the region (outside the ball when `avoid`) get shorter
    /// distances through it. Notes when rounding absorbed an arc length (`absorbed`).
    #[inline]
    fn relax(&mut self, g: &WeightedGraph, around: usize, node: u32, d: f64, avoid: bool) {
        for ad in g.neighbours(around) {
            let lj = self.local[ad.node as usize];
            if lj == NONE || ad.w <= 0.0 {
                continue;
            }
            let v = lj as usize;
            if self.settled[v] || (avoid && self.in_ball[v]) {
                continue;
            }
            let nd = d + 1.0 / ad.w.max(1e-12);
            self.absorbed |= nd <= d;
            if nd < self.dist[v] {
                self.dist[v] = nd;
                self.pred[v] = node;
                self.heap.push_or_decrease(nd, lj);
            }
        }
    }

    /// Resets the sweep scratch (distances, settled flags, predecessors) for `nr` nodes.
    fn clear_sweep(&mut self, nr: usize) {
        self.dist.clear();
        self.dist.resize(nr, f64::INFINITY);
        self.settled.clear();
        self.settled.resize(nr, false);
        self.pred.clear();
        self.pred.resize(nr, NONE);
    }

    /// The full sweep from `src` (as [`Self::dijkstra`] with no limit), derived from the
    /// parent region's sweep from the same node: `prev` holds its settled nodes in order
    /// (global ids; distances and predecessors in `gdist` / `gpred`).
    ///
    /// A node whose parent-sweep predecessor chain stays inside this region keeps its
    /// distance: that path is still here, and no path can be shorter in a subgraph
    /// (float sums along a path only grow, so the sweep's distances are the minimum
    /// over paths of the left-to-right float sums, in any subgraph too). The others
    /// (those whose chain left, i.e. the parent's shortest-path subtrees hanging below
    /// the removed nodes) are swept again from the kept ones, with the same arithmetic.
    /// The settled nodes are then merged in `(distance, node)` order — the order a full
    /// sweep settles them in when no relaxation is absorbed by rounding; if one is
    /// (here or in the parent's sweep, which is then not kept), the full sweep is run.
    fn dijkstra_derived(&mut self, g: &WeightedGraph, nodes: &[u32], src: u32, prev: &[u32]) {
        let nr = nodes.len();
        self.clear_sweep(nr);
        self.absorbed = false;
        self.heap.reset(nr);
        self.kept.clear();
        self.order.clear();
        // 1. Kept: the predecessor is kept (prev is in settle order, so it came first).
        for &x in prev {
            let lx = self.local[x as usize];
            if lx == NONE {
                continue;
            }
            let p = self.gpred[x as usize];
            let lp = if p == NONE {
                NONE
            } else {
                self.local[p as usize]
            };
            let keep = if p == NONE {
                lx == src
            } else {
                lp != NONE && self.settled[lp as usize]
            };
            if keep {
                self.settled[lx as usize] = true;
                self.dist[lx as usize] = self.gdist[x as usize];
                self.pred[lx as usize] = lp;
                self.kept.push(lx);
            } else {
                self.order.push(lx);
            }
        }
        if self.kept.first() != Some(&src) {
            // Not the sweep of this source (cannot happen): sweep in full.
            return self.dijkstra(g, nodes, src, false, usize::MAX);
        }
        // 2. The others: labels from their kept neighbours, then Dijkstra among them.
        for k in 0..self.order.len() {
            let v = self.order[k] as usize;
            for ad in g.neighbours(nodes[v] as usize) {
                let lj = self.local[ad.node as usize];
                if lj == NONE || ad.w <= 0.0 || !self.settled[lj as usize] {
                    continue;
                }
                let d = self.dist[lj as usize];
                let nd = d + 1.0 / ad.w.max(1e-12);
                self.absorbed |= nd <= d;
                if nd < self.dist[v] {
                    self.dist[v] = nd;
                    self.pred[v] = lj;
                }
            }
            if self.dist[v] < f64::INFINITY {
                self.heap.push_or_decrease(self.dist[v], v as u32);
            }
        }
        self.order.clear();
        while let Some((d, node)) = self.heap.pop() {
            let u = node as usize;
            self.settled[u] = true;
            self.order.push(node);
            self.relax(g, nodes[u] as usize, node, d, false);
        }
        self.stats.dijkstra_reused.0 += 1;
        self.stats.dijkstra_reused.1 += self.order.len();
        if self.absorbed {
            return self.dijkstra(g, nodes, src, false, usize::MAX);
        }
        // 3. Merge by (distance, node).
        let mut merged = std::mem::take(&mut self.order_a);
        merged.clear();
        let (mut i, mut j) = (0, 0);
        let key = |d: &[f64], x: u32| NodeHeap::key(d[x as usize], x);
        while i < self.kept.len() && j < self.order.len() {
            let (x, y) = (self.kept[i], self.order[j]);
            if key(&self.dist, x) < key(&self.dist, y) {
                merged.push(x);
                i += 1;
            } else {
                merged.push(y);
                j += 1;
            }
        }
        merged.extend_from_slice(&self.kept[i..]);
        merged.extend_from_slice(&self.order[j..]);
        self.order_a = std::mem::replace(&mut self.order, merged);
    }

    /// Dijkstra over the region (local indices) from `src` with ℓ(e) = 1 / w (edges with
    /// w = 0 are absent). With `avoid`, nodes in `in_ball` are not entered. Fills
    /// `order` with the settled nodes in order of non-decreasing distance; stops after
    /// `limit` nodes.
    fn dijkstra(&mut self, g: &WeightedGraph, nodes: &[u32], src: u32, avoid: bool, limit: usize) {
        let nr = nodes.len();
        self.clear_sweep(nr);
        self.order.clear();
        self.absorbed = false;
        self.heap.reset(nr);
        self.dist[src as usize] = 0.0;
        self.heap.push_or_decrease(0.0, src);
        while let Some((d, node)) = self.heap.pop() {
            let u = node as usize;
            self.settled[u] = true;
            self.order.push(node);
            if self.order.len() >= limit {
                break;
            }
            self.relax(g, nodes[u] as usize, node, d, avoid);
        }
        if limit == usize::MAX {
            self.stats.dijkstra_full.0 += 1;
            self.stats.dijkstra_full.1 += self.order.len();
        }
    }
}

/// A segmented log-polar grid: the affinity graph, its partition and per-region
/// intensity/disparity statistics (`stats[r]` describes region `r` of
/// `partition.labels`).
#[derive(Debug, Clone)]
pub struct GridSegmentation {
    /// The affinity graph.
    pub graph: AffinityGraph,
    /// The partition.
    pub partition: Partition,
    /// Statistics per region.
    pub stats: Vec<RegionStats>,
}

/// Build the affinity graph of a log-polar grid, partition it and compute region
/// statistics: the whole segmentation step in one call (see
/// [`AffinityGraph::build`], [`partition`], [`region_stats`]).
///
/// ```
/// use vigil::vista::graph::AffinityParams;
/// use vigil::vista::partition::{segment, PartitionMode, PartitionParams};
/// // 4 rings × 8 wedges: a dark half and a bright half.
/// let intensity: Vec<f32> = (0..32).map(|p| if p % 8 < 4 { 20.0 } else { 200.0 }).collect();
/// let disparity = vec![f32::NAN; 32];
/// let params = PartitionParams { k: Some(2), max_cut: None, min_region: 4, mode: PartitionMode::Fast };
/// let s = segment(4, 8, &intensity, &disparity, &AffinityParams::default(), &params).unwrap();
/// assert_eq!(s.partition.num_regions(), 2);
/// assert!(s.stats.iter().all(|r| r.size == 16));
/// ```
pub fn segment(
    rings: usize,
    wedges: usize,
    intensity: &[f32],
    disparity: &[f32],
    affinity: &AffinityParams,
    params: &PartitionParams,
) -> Result<GridSegmentation, GraphError> {
    let graph = AffinityGraph::build(rings, wedges, intensity, disparity, affinity)?;
    let partition = partition(&graph.graph, params)?;
    let stats = region_stats(&partition.labels, intensity, disparity)?;
    Ok(GridSegmentation {
        graph,
        partition,
        stats,
    })
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // pairwise loops over node indices read clearer
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    fn random_graph(seed: u64, n: usize, m: usize) -> WeightedGraph {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut t = Vec::new();
        // A spanning path keeps most graphs connected; extra random edges.
        for i in 1..n {
            if rng.gen_bool(0.9) {
                t.push((i - 1, i, rng.gen_range(1..10) as f64));
            }
        }
        for _ in 0..m {
            let u = rng.gen_range(0..n);
            let v = rng.gen_range(0..n);
            if u != v {
                t.push((u, v, rng.gen_range(0..10) as f64));
            }
        }
        WeightedGraph::from_triples(n, &t).unwrap()
    }

    /// λ(u, v) for all pairs by enumerating every subset (tiny graphs only).
    fn brute_lambda(g: &WeightedGraph) -> Vec<Vec<f64>> {
        let n = g.n();
        let mut lam = vec![vec![f64::INFINITY; n]; n];
        let mut side = vec![false; n];
        for mask in 1u32..(1 << n) - 1 {
            for (i, s) in side.iter_mut().enumerate() {
                *s = mask >> i & 1 == 1;
            }
            let c = g.cut_weight_bool(&side);
            for u in 0..n {
                for v in 0..n {
                    if side[u] && !side[v] && c < lam[u][v] {
                        lam[u][v] = c;
                        lam[v][u] = c;
                    }
                }
            }
        }
        lam
    }

    /// Wu–Leahy cost of a labelling: max λ over node pairs in different parts.
    fn cost(lam: &[Vec<f64>], labels: &[u32]) -> f64 {
        let n = labels.len();
        let mut c: f64 = 0.0;
        for u in 0..n {
            for v in 0..n {
                if labels[u] != labels[v] {
                    c = c.max(lam[u][v]);
                }
            }
        }
        c
    }

    /// Minimum cost over all partitions into exactly k parts (restricted growth strings).
    fn brute_opt(lam: &[Vec<f64>], n: usize, k: usize) -> f64 {
        fn rec(
            i: usize,
            n: usize,
            k: usize,
            used: u32,
            lab: &mut Vec<u32>,
            lam: &[Vec<f64>],
            best: &mut f64,
        ) {
            if i == n {
                if used as usize == k {
                    *best = best.min(cost(lam, lab));
                }
                return;
            }
            if (used as usize) + (n - i) < k {
                return;
            }
            for l in 0..=used.min(k as u32 - 1) {
                lab[i] = l;
                rec(i + 1, n, k, used.max(l + 1), lab, lam, best);
            }
        }
        let mut best = f64::INFINITY;
        let mut lab = vec![0u32; n];
        rec(0, n, k, 0, &mut lab, lam, &mut best);
        best
    }

    fn exact(k: usize) -> PartitionParams {
        PartitionParams {
            k: Some(k),
            max_cut: None,
            min_region: 1,
            mode: PartitionMode::Exact,
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn gomory_hu_is_a_cut_tree(seed in any::<u64>(), n in 2usize..8, m in 0usize..12) {
            let g = random_graph(seed, n, m);
            let lam = brute_lambda(&g);
            let tree = GomoryHuTree::build(&g);
            prop_assert_eq!(tree.parent[0], NONE);
            for u in 0..n {
                for v in 0..n {
                    if u != v {
                        prop_assert_eq!(tree.min_cut_value(u, v), lam[u][v], "pair {} {}", u, v);
                    }
                }
            }
            // Cut property: removing tree edge (i, parent i) gives a cut of that weight.
            for i in 1..n {
                let mut side = vec![false; n];
                for (x, s) in side.iter_mut().enumerate() {
                    // x is below i if i is on x's path to the root.
                    let mut y = x as u32;
                    while y != NONE { if y as usize == i { *s = true; break; } y = tree.parent[y as usize]; }
                }
                prop_assert_eq!(g.cut_weight_bool(&side), tree.weight[i]);
            }
        }

        #[test]
        fn exact_partition_is_optimal(seed in any::<u64>(), n in 2usize..8, m in 0usize..12, k in 1usize..6) {
            let g = random_graph(seed, n, m);
            let k = k.min(n);
            let lam = brute_lambda(&g);
            let p = partition(&g, &exact(k)).unwrap();
            prop_assert_eq!(p.num_regions(), k);
            prop_assert_eq!(p.stop, StopReason::ReachedK);
            let opt = brute_opt(&lam, n, k);
            prop_assert_eq!(cost(&lam, &p.labels), opt);
            if k > 1 { prop_assert_eq!(p.max_cut_value(), opt); }
            // Cut values are the non-decreasing lightest tree edges.
            for w in p.cuts.windows(2) { prop_assert!(w[0].value <= w[1].value); }
        }

        #[test]
        fn fast_respects_rules(seed in any::<u64>(), n in 2usize..60, m in 0usize..120,
                               k in 1usize..10, min_region in 1usize..6) {
            let g = random_graph(seed, n, m);
            let k = k.min(n);
            let p = partition(&g, &PartitionParams { k: Some(k), max_cut: None, min_region, mode: PartitionMode::Fast }).unwrap();
            prop_assert!(p.num_regions() <= k);
            prop_assert_eq!(p.cuts.len() + 1, p.num_regions());
            if p.num_regions() > 1 {
                for r in &p.regions { prop_assert!(r.size >= min_region, "region of {} < {}", r.size, min_region); }
            }
            if p.num_regions() < k { prop_assert_eq!(p.stop, StopReason::MinRegion); }
            let total: usize = p.regions.iter().map(|r| r.size).sum();
            prop_assert_eq!(total, n);
            // Each recorded cut value equals the weight between its two parts at the time,
            // so the sum of all cuts is the total boundary weight of the final partition.
            let cut_sum: f64 = p.cuts.iter().map(|c| c.value).sum();
            prop_assert!((cut_sum - g.cut_weight(&p.labels)).abs() < 1e-9);
            // Exact mode is optimal: the fast partition cannot beat it.
            if n <= 12 && p.num_regions() > 1 && min_region == 1 {
                let tree = GomoryHuTree::build(&g);
                let ex = partition(&g, &exact(p.num_regions())).unwrap();
                let mut fc: f64 = 0.0;
                for u in 0..n { for v in 0..n { if p.labels[u] != p.labels[v] { fc = fc.max(tree.min_cut_value(u, v)); } } }
                prop_assert!(fc >= ex.max_cut_value() - 1e-12);
            }
        }
    }

    /// Four blocks of distinct intensity on a 16 × 32 log-polar grid.
    fn blocks() -> (AffinityGraph, Vec<u32>, Vec<f32>, Vec<f32>) {
        let (rings, wedges) = (16, 32);
        let mut i = vec![0f32; rings * wedges];
        let mut d = vec![f32::NAN; rings * wedges];
        let mut truth = vec![0u32; rings * wedges];
        let mut rng = Pcg64::seed_from_u64(5);
        for r in 0..rings {
            for w in 0..wedges {
                let b = (r >= 8) as u32 * 2 + (w >= 16) as u32;
                truth[r * wedges + w] = b;
                i[r * wedges + w] = 40.0 + 60.0 * b as f32 + rng.gen_range(-3.0..3.0);
                d[r * wedges + w] = if rng.gen_bool(0.8) {
                    4.0 + 3.0 * b as f32
                } else {
                    f32::NAN
                };
            }
        }
        let g = AffinityGraph::build(rings, wedges, &i, &d, &AffinityParams::default()).unwrap();
        (g, truth, i, d)
    }

    #[test]
    fn warm_started_and_threaded_cuts_give_the_cold_partitions() {
        // Random grids (no structure: every cut is a full-region solve) and log-polar
        // scenes (equal weights inside patches), ≥ 1024 nodes so warm starts happen.
        use crate::vista::graph::{random_grid_graph, synthetic_sectors};
        let mut graphs: Vec<WeightedGraph> =
            (1..=3).map(|s| random_grid_graph(s, 32, 64)).collect();
        for seed in [3, 7] {
            let (i, d) = synthetic_sectors(32, 64, 6, seed);
            graphs.push(
                AffinityGraph::build(32, 64, &i, &d, &AffinityParams::default())
                    .unwrap()
                    .graph,
            );
        }
        let (mut used, mut derived) = (0, 0);
        for (gi, g) in graphs.iter().enumerate() {
            for k in [6, 12] {
                let p = PartitionParams {
                    k: Some(k),
                    max_cut: None,
                    min_region: 8,
                    mode: PartitionMode::Fast,
                };
                let mut cold = Partitioner::new();
                cold.set_warm_start(false);
                let want = cold.run(g, &p).unwrap();
                assert_eq!(cold.warm_counts(), (0, 0));
                assert_eq!(cold.pass_stats().dijkstra_reused.0, 0);
                for threads in [1, 2] {
                    let mut warm = Partitioner::new();
                    warm.set_threads(threads);
                    let got = warm.run(g, &p).unwrap();
                    assert_eq!(
                        got.labels, want.labels,
                        "graph {gi} k {k} threads {threads}"
                    );
                    assert_eq!(got.cuts, want.cuts, "graph {gi} k {k} threads {threads}");
                    assert_eq!(got.stop, want.stop);
                    used += warm.warm_counts().0;
                    derived += warm.pass_stats().dijkstra_reused.0;
                }
            }
        }
        assert!(used > 0, "no cut was warm-started");
        assert!(derived > 0, "no sweep was derived");
    }

    /// Settle order and distances of the last sweep (settled nodes only).
    fn sweep_of(p: &Partitioner) -> Vec<(u32, u64)> {
        p.order
            .iter()
            .map(|&x| (x, p.dist[x as usize].to_bits()))
            .collect()
    }

    #[test]
    fn derived_sweeps_equal_full_sweeps() {
        // Real weights (random grids) and small-integer weights (many equal distances),
        // children made by removing a random blob and a few scattered nodes, three
        // generations deep (each derived from the previous derived sweep).
        use crate::vista::graph::random_grid_graph;
        let (mut checked, mut recomputed, mut total) = (0, 0, 0);
        for seed in 0..24u64 {
            let g = if seed % 2 == 0 {
                random_grid_graph(seed, 16, 24)
            } else {
                random_graph(seed, 300, 700)
            };
            let n = g.n();
            let mut rng = Pcg64::seed_from_u64(seed);
            let mut p = Partitioner::new();
            p.local = vec![NONE; n];
            p.gdist = vec![f64::INFINITY; n];
            p.gpred = vec![NONE; n];
            let mut nodes: Vec<u32> = (0..n as u32).collect();
            let a = rng.gen_range(0..n) as u32;
            let mut prev: Option<Vec<u32>> = None;
            for _generation in 0..3 {
                for (li, &x) in nodes.iter().enumerate() {
                    p.local[x as usize] = li as u32;
                }
                let la = p.local[a as usize];
                p.dijkstra(&g, &nodes, la, false, usize::MAX);
                let full = sweep_of(&p);
                let clean = !p.absorbed;
                if let Some(prev) = &prev {
                    p.dijkstra_derived(&g, &nodes, la, prev);
                    assert_eq!(sweep_of(&p), full, "seed {seed}");
                    checked += 1;
                    recomputed += p.stats.dijkstra_reused.1;
                    total += full.len();
                    p.stats = PassStats::default();
                }
                assert!(clean, "seed {seed}: no absorption with these weights");
                std::mem::swap(&mut p.order, &mut p.order_a);
                std::mem::swap(&mut p.dist, &mut p.dist_a);
                std::mem::swap(&mut p.pred, &mut p.pred_a);
                prev = Some(p.keep_sweep(&nodes));
                for &x in &nodes {
                    p.local[x as usize] = NONE;
                }
                // The child: remove a breadth-first blob around a random node and a few
                // scattered nodes (never a).
                let mut gone = vec![false; n];
                let c = nodes[rng.gen_range(0..nodes.len())];
                let want = rng.gen_range(1..nodes.len() / 4 + 2);
                let mut queue = std::collections::VecDeque::from([c]);
                let mut taken = 0;
                let inside: std::collections::HashSet<u32> = nodes.iter().copied().collect();
                while let Some(x) = queue.pop_front() {
                    if taken >= want || gone[x as usize] || x == a {
                        continue;
                    }
                    gone[x as usize] = true;
                    taken += 1;
                    for ad in g.neighbours(x as usize) {
                        if inside.contains(&ad.node) && !gone[ad.node as usize] {
                            queue.push_back(ad.node);
                        }
                    }
                }
                for _ in 0..3 {
                    let x = nodes[rng.gen_range(0..nodes.len())];
                    gone[x as usize] = x != a;
                }
                nodes.retain(|&x| !gone[x as usize]);
            }
        }
        assert_eq!(checked, 48);
        // The point of it: most distances are kept.
        assert!(recomputed < total, "{recomputed} of {total} settled again");
        println!("derived sweeps: {recomputed} of {total} nodes settled again");
    }

    #[test]
    fn fast_recovers_blocks() {
        let (g, truth, i, d) = blocks();
        let p = partition(
            &g.graph,
            &PartitionParams {
                k: Some(4),
                max_cut: None,
                min_region: 8,
                mode: PartitionMode::Fast,
            },
        )
        .unwrap();
        assert_eq!(p.num_regions(), 4);
        // Same partition as the truth up to renaming.
        let mut map = [NONE; 4];
        for (x, &l) in p.labels.iter().enumerate() {
            let t = truth[x] as usize;
            if map[t] == NONE {
                map[t] = l;
            }
            assert_eq!(map[t], l, "node {x}");
        }
        let stats = region_stats(&p.labels, &i, &d).unwrap();
        for s in &stats {
            assert_eq!(s.size, 128);
            assert!(s.disparity_count > 80 && s.disparity_std < 1e-6);
        }
        // The max_cut rule: a threshold below every block boundary (the weakest, between
        // blocks 120 grey levels apart, is ≈ 1e-23) gives one region.
        let one = partition(
            &g.graph,
            &PartitionParams {
                k: None,
                max_cut: Some(1e-30),
                min_region: 8,
                mode: PartitionMode::Fast,
            },
        )
        .unwrap();
        assert_eq!(one.num_regions(), 1);
        assert!(matches!(one.stop, StopReason::MaxCutExceeded { .. }));
        // A threshold above the block boundaries but below cutting inside a block: 4.
        let four = partition(
            &g.graph,
            &PartitionParams {
                k: None,
                max_cut: Some(0.5),
                min_region: 8,
                mode: PartitionMode::Fast,
            },
        )
        .unwrap();
        assert_eq!(four.num_regions(), 4, "{:?}", four.cuts);
    }

    #[test]
    fn min_region_stops_tiny_slices() {
        // A grid whose corner node is weakly attached: plain min cut isolates it.
        let (g, ..) = blocks();
        let mut t: Vec<(usize, usize, f64)> = g
            .graph
            .edges()
            .iter()
            .map(|e| (e.u as usize, e.v as usize, e.w))
            .collect();
        for e in &mut t {
            if e.0 == 0 || e.1 == 0 {
                e.2 = 1e-40;
            }
        }
        let gw = WeightedGraph::from_triples(g.graph.n(), &t).unwrap();
        let p1 = partition(
            &gw,
            &PartitionParams {
                k: Some(2),
                max_cut: None,
                min_region: 1,
                mode: PartitionMode::Exact,
            },
        )
        .unwrap();
        assert_eq!(p1.regions.iter().map(|r| r.size).min(), Some(1));
        let p2 = partition(
            &gw,
            &PartitionParams {
                k: Some(2),
                max_cut: None,
                min_region: 16,
                mode: PartitionMode::Fast,
            },
        )
        .unwrap();
        assert!(p2.regions.iter().all(|r| r.size >= 16));
        let p3 = partition(
            &gw,
            &PartitionParams {
                k: Some(2),
                max_cut: None,
                min_region: 16,
                mode: PartitionMode::Exact,
            },
        )
        .unwrap();
        assert!(p3.regions.iter().all(|r| r.size >= 16));
    }

    #[test]
    fn bad_params() {
        let g = random_graph(1, 5, 5);
        let p = |k, max_cut| PartitionParams {
            k,
            max_cut,
            min_region: 1,
            mode: PartitionMode::Fast,
        };
        assert!(matches!(
            partition(&g, &p(Some(6), None)),
            Err(GraphError::TooManyRegions { k: 6, n: 5 })
        ));
        assert!(matches!(
            partition(&g, &p(None, None)),
            Err(GraphError::NoStoppingRule)
        ));
        assert!(matches!(
            partition(&g, &p(Some(0), None)),
            Err(GraphError::InvalidParameter { field: "k", .. })
        ));
        assert!(matches!(
            partition(&g, &p(None, Some(f64::NAN))),
            Err(GraphError::InvalidParameter {
                field: "max_cut",
                ..
            })
        ));
        assert!(matches!(
            region_stats(&[0, 0], &[1.0], &[1.0, 1.0]),
            Err(GraphError::LengthMismatch {
                field: "intensity",
                ..
            })
        ));
        // k = n splits to singletons.
        let all = partition(
            &g,
            &PartitionParams {
                k: Some(5),
                max_cut: None,
                min_region: 1,
                mode: PartitionMode::Exact,
            },
        )
        .unwrap();
        assert_eq!(all.num_regions(), 5);
    }
}
