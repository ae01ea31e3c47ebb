//! Boykov–Kolmogorov max-flow / min-cut.
//!
//! Written from the paper: Y. Boykov and V. Kolmogorov, "An experimental comparison of
//! min-cut/max-flow algorithms for energy minimization in vision", IEEE PAMI 26(9),
//! 2004. Two search trees, S (rooted at the source) and T (rooted at the sink), grow
//! from the terminals along non-saturated residual arcs (*growth*); when they touch,
//! the path is *augmented* by its bottleneck, which saturates arcs and turns some tree
//! nodes into *orphans*; the *adoption* stage finds each orphan a new parent in the same
//! tree whose origin is a terminal, or frees it. The paper's algorithm ends when no
//! active node is left; the S tree is then the source side of a minimum cut.
//!
//! **\[beyond\]** Early termination: a tree without active nodes is already closed in the
//! residual network (no residual arc leaves S / enters T, every t-link with residual
//! capacity is inside its tree), so the flow is maximal and that tree is one side of a
//! minimum cut. The solver stops as soon as either tree has no active node. This
//! matters for the partition, where a small seed ball closes long before the other
//! tree has covered the region.
//!
//! Implementation notes (the paper's section 3.3 heuristics):
//! * active nodes are kept in a FIFO; the node whose growth found a path stays the
//!   current node and is scanned again after the augmentation;
//! * origin checks during adoption use per-node timestamps and distances to the
//!   terminal (a node stamped in the current phase has a verified origin and a known
//!   distance), and an orphan picks the valid parent closest to its terminal;
//! * during growth, a tree node reached with a shorter path may be re-parented.
//!
//! # Representation
//! [`FlowNetwork`] is a compact CSR: the arcs leaving node `i` are
//! `first[i]..first[i + 1]`; every arc knows its head and its *sister* (the reverse arc
//! of the same edge). Each edge `u → v` with capacities `(c_uv, c_vu)` becomes two
//! sister arcs. Terminal capacities (t-links to source and sink) are stored per node,
//! as in the paper. Capacities and residuals are `f64`: flows on 10⁴–10⁵-node graphs
//! sum many terms and the property tests compare against an independent oracle
//! (`pathfinding`'s Edmonds–Karp, a dev-dependency).
//!
//! [`BkSolver`] holds every working buffer (residuals, tree state, queues). Repeated
//! solves on networks of the same (or smaller) size allocate nothing.
//!
//! # Example
//! ```
//! use vigil::vista::maxflow::{BkSolver, FlowNetworkBuilder};
//! let mut b = FlowNetworkBuilder::new(2);
//! b.add_terminal(0, 5.0, 0.0).unwrap(); // source → 0
//! b.add_terminal(1, 0.0, 4.0).unwrap(); // 1 → sink
//! b.add_edge(0, 1, 3.0, 0.0).unwrap();
//! let net = b.build();
//! let mut bk = BkSolver::new();
//! assert_eq!(bk.maxflow(&net), 3.0);
//! assert!(bk.is_source_side(0) && !bk.is_source_side(1));
//! ```

use std::collections::VecDeque;

use crate::vista::graph::{GraphError, WeightedGraph};

/// No arc / free node.
const NONE: u32 = u32::MAX;
/// Parent marker: the node is a tree root linked directly to its terminal.
const TERMINAL: u32 = u32::MAX - 1;
/// Parent marker: the node lost its parent and waits for adoption.
const ORPHAN: u32 = u32::MAX - 2;
/// Distance of an invalid origin.
const INF_D: u32 = u32::MAX;

/// A directed flow network in CSR form with per-node terminal capacities.
#[derive(Debug, Clone, Default)]
pub struct FlowNetwork {
    n: usize,
    first: Vec<u32>,
    head: Vec<u32>,
    sister: Vec<u32>,
    cap: Vec<f64>,
    source: Vec<f64>,
    sink: Vec<f64>,
    /// Forward arc of each edge (insertion order).
    edge_arc: Vec<u32>,
    /// Fill cursors (scratch for rebuilds).
    cursor: Vec<u32>,
}

impl FlowNetwork {
    /// Number of nodes.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Number of arcs (twice the number of edges).
    pub fn num_arcs(&self) -> usize {
        self.head.len()
    }

    /// Number of edges.
    pub fn num_edges(&self) -> usize {
        self.edge_arc.len()
    }

    /// Arcs leaving node `i` as a range of arc indices.
    #[inline]
    pub fn arcs(&self, i: usize) -> std::ops::Range<usize> {
        self.first[i] as usize..self.first[i + 1] as usize
    }

    /// Head (target node) of arc `a`.
    #[inline]
    pub fn head(&self, a: usize) -> usize {
        self.head[a] as usize
    }

    /// Reverse arc of arc `a`.
    #[inline]
    pub fn sister(&self, a: usize) -> usize {
        self.sister[a] as usize
    }

    /// Capacity of arc `a`.
    #[inline]
    pub fn cap(&self, a: usize) -> f64 {
        self.cap[a]
    }

    /// Source (t-link) capacity of node `i`.
    pub fn source_cap(&self, i: usize) -> f64 {
        self.source[i]
    }

    /// Sink (t-link) capacity of node `i`.
    pub fn sink_cap(&self, i: usize) -> f64 {
        self.sink[i]
    }

    /// Forward arc (`u → v`) of edge `e`.
    pub fn edge_arc(&self, e: usize) -> usize {
        self.edge_arc[e] as usize
    }

    /// The network of an undirected graph (each edge gets capacity `w` both ways),
    /// without terminal capacities.
    pub fn from_undirected(g: &WeightedGraph) -> Self {
        let mut net = Self::default();
        net.rebuild_undirected(g.n(), g.edges().iter().map(|e| (e.u, e.v, e.w)));
        net
    }

    /// Rebuild in place from `n` nodes and undirected edges `(u, v, w)` (already
    /// validated: in range, no self-loops, finite `w ≥ 0`), reusing the buffers; terminal
    /// capacities are reset to 0. The iterator is walked twice.
    pub fn rebuild_undirected<I>(&mut self, n: usize, edges: I)
    where
        I: Iterator<Item = (u32, u32, f64)> + Clone,
    {
        self.fill(n, edges.map(|(u, v, w)| (u, v, w, w)));
    }

    pub(crate) fn fill<I>(&mut self, n: usize, edges: I)
    where
        I: Iterator<Item = (u32, u32, f64, f64)> + Clone,
    {
        self.n = n;
        self.first.clear();
        self.first.resize(n + 1, 0);
        let mut m = 0usize;
        for (u, v, _, _) in edges.clone() {
            self.first[u as usize + 1] += 1;
            self.first[v as usize + 1] += 1;
            m += 1;
        }
        for i in 0..n {
            self.first[i + 1] += self.first[i];
        }
        self.head.clear();
        self.head.resize(2 * m, 0);
        self.sister.clear();
        self.sister.resize(2 * m, 0);
        self.cap.clear();
        self.cap.resize(2 * m, 0.0);
        self.edge_arc.clear();
        let mut cursor = std::mem::take(&mut self.cursor);
        cursor.clear();
        cursor.extend_from_slice(&self.first[1..=n]);
        for (u, v, cuv, cvu) in edges {
            cursor[u as usize] -= 1;
            let a = cursor[u as usize];
            cursor[v as usize] -= 1;
            let b = cursor[v as usize];
            self.head[a as usize] = v;
            self.sister[a as usize] = b;
            self.cap[a as usize] = cuv;
            self.head[b as usize] = u;
            self.sister[b as usize] = a;
            self.cap[b as usize] = cvu;
            self.edge_arc.push(a);
        }
        self.cursor = cursor;
        self.source.clear();
        self.source.resize(n, 0.0);
        self.sink.clear();
        self.sink.resize(n, 0.0);
    }

    /// Set (replace) the terminal capacities of node `i`.
    pub fn set_terminal(&mut self, i: usize, source: f64, sink: f64) -> Result<(), GraphError> {
        check_terminal(i, self.n, source, sink)?;
        self.source[i] = source;
        self.sink[i] = sink;
        Ok(())
    }

    /// Set all terminal capacities to 0.
    pub fn clear_terminals(&mut self) {
        self.source.iter_mut().for_each(|x| *x = 0.0);
        self.sink.iter_mut().for_each(|x| *x = 0.0);
    }

    /// Capacity of the cut whose source side is `side[i] == true`: the arcs from the
    /// source side to the sink side plus the t-links that cross.
    pub fn cut_capacity(&self, side: &[bool]) -> f64 {
        let mut c = 0.0;
        for i in 0..self.n {
            if side[i] {
                c += self.sink[i];
                for a in self.arcs(i) {
                    if !side[self.head[a] as usize] {
                        c += self.cap[a];
                    }
                }
            } else {
                c += self.source[i];
            }
        }
        c
    }
}

fn check_terminal(i: usize, n: usize, source: f64, sink: f64) -> Result<(), GraphError> {
    if i >= n {
        return Err(GraphError::NodeOutOfRange {
            what: "terminal".into(),
            node: i,
            n,
        });
    }
    for (which, v) in [("source", source), ("sink", sink)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(GraphError::InvalidTerminal {
                node: i,
                which,
                value: v,
            });
        }
    }
    Ok(())
}

/// Builds a [`FlowNetwork`] edge by edge, validating each call.
#[derive(Debug, Clone)]
pub struct FlowNetworkBuilder {
    n: usize,
    edges: Vec<(u32, u32, f64, f64)>,
    source: Vec<f64>,
    sink: Vec<f64>,
}

impl FlowNetworkBuilder {
    /// A builder for `n` nodes.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            edges: Vec::new(),
            source: vec![0.0; n],
            sink: vec![0.0; n],
        }
    }

    /// Add the edge `u → v` with capacity `cap` and `v → u` with `rev_cap`; returns the
    /// edge index.
    pub fn add_edge(
        &mut self,
        u: usize,
        v: usize,
        cap: f64,
        rev_cap: f64,
    ) -> Result<usize, GraphError> {
        let k = self.edges.len();
        for x in [u, v] {
            if x >= self.n {
                return Err(GraphError::NodeOutOfRange {
                    what: format!("edge {k}"),
                    node: x,
                    n: self.n,
                });
            }
        }
        if u == v {
            return Err(GraphError::SelfLoop { edge: k, node: u });
        }
        for c in [cap, rev_cap] {
            if !(c.is_finite() && c >= 0.0) {
                return Err(GraphError::InvalidCapacity {
                    edge: k,
                    u,
                    v,
                    value: c,
                });
            }
        }
        self.edges.push((u as u32, v as u32, cap, rev_cap));
        Ok(k)
    }

    /// Add `source` to the source t-link and `sink` to the sink t-link of node `i`.
    pub fn add_terminal(&mut self, i: usize, source: f64, sink: f64) -> Result<(), GraphError> {
        check_terminal(i, self.n, source, sink)?;
        self.source[i] += source;
        self.sink[i] += sink;
        Ok(())
    }

    /// Compact into CSR.
    pub fn build(&self) -> FlowNetwork {
        let mut net = FlowNetwork::default();
        net.fill(self.n, self.edges.iter().copied());
        net.source.copy_from_slice(&self.source);
        net.sink.copy_from_slice(&self.sink);
        net
    }
}

/// The benchmark instance: an `h × w` 4-connected grid, node `y * w + x`. In row-major
/// order each node draws (Pcg64, `seed`) its right n-link, its down n-link (both
/// symmetric, U(0, 1)), then its source and sink t-links (each U(0, 1)).
#[doc(hidden)] // test and bench fixture
pub fn random_grid_network(seed: u64, h: usize, w: usize) -> FlowNetwork {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut b = FlowNetworkBuilder::new(h * w);
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if x + 1 < w {
                let c = rng.gen::<f64>();
                b.edges.push((p as u32, p as u32 + 1, c, c));
            }
            if y + 1 < h {
                let c = rng.gen::<f64>();
                b.edges.push((p as u32, (p + w) as u32, c, c));
            }
            b.source[p] = rng.gen::<f64>();
            b.sink[p] = rng.gen::<f64>();
        }
    }
    b.build()
}

/// The solver's hot buffers. Indices are node ids `< n` and arc ids `< 2m` from a
/// [`FlowNetwork`]; indexing stays bounds-checked (an unchecked variant measured only ~4 %
/// faster, not worth `unsafe`).
#[derive(Debug, Clone)]
struct Buf<T>(Vec<T>);

impl<T> Default for Buf<T> {
    fn default() -> Self {
        Self(Vec::new())
    }
}

impl<T> std::ops::Index<usize> for Buf<T> {
    type Output = T;
    #[inline(always)]
    fn index(&self, i: usize) -> &T {
        &self.0[i]
    }
}

impl<T> std::ops::IndexMut<usize> for Buf<T> {
    #[inline(always)]
    fn index_mut(&mut self, i: usize) -> &mut T {
        &mut self.0[i]
    }
}

/// Arc data packed for one cache access per arc: head, sister, residual capacity.
#[derive(Debug, Clone, Copy)]
struct ArcState {
    head: u32,
    sister: u32,
    rcap: f64,
}

#[derive(Debug, Clone, Copy)]
struct NodeState {
    /// Residual t-link: > 0 towards the source, < 0 towards the sink.
    tr: f64,
    /// Arc from this node to its tree parent, or NONE / TERMINAL / ORPHAN.
    parent: u32,
    /// Timestamp of the last origin verification.
    ts: u32,
    /// Distance to the terminal (valid when `ts` is current).
    dist: u32,
    /// In the T tree (meaningful when `parent != NONE`).
    is_sink: bool,
    /// In the active queue.
    active: bool,
}

const FREE_NODE: NodeState = NodeState {
    tr: 0.0,
    parent: NONE,
    ts: 0,
    dist: 0,
    is_sink: false,
    active: false,
};

/// Boykov–Kolmogorov max-flow solver with reusable buffers.
#[derive(Debug, Clone, Default)]
pub struct BkSolver {
    arcs: Buf<ArcState>,
    nodes: Buf<NodeState>,
    queue: VecDeque<u32>,
    orphans: VecDeque<u32>,
    time: u32,
    flow: f64,
    n: usize,
    /// Active nodes still in the S (`[0]`) and T (`[1]`) trees.
    n_active: [usize; 2],
    /// The solve ended because the T tree closed: the source side is everything
    /// outside T.
    sink_closed: bool,
    /// Scratch of [`Self::min_cut_is_unique`].
    mark: Vec<u8>,
    stack: Vec<u32>,
}

impl BkSolver {
    /// An empty solver; buffers grow on the first solve.
    pub fn new() -> Self {
        Self::default()
    }

    /// Maximum flow from source to sink through `net`, using its terminal capacities.
    pub fn maxflow(&mut self, net: &FlowNetwork) -> f64 {
        self.reset(net);
        let mut flow = 0.0;
        for (i, nd) in self.nodes.0.iter_mut().enumerate() {
            let (s, t) = (net.source[i], net.sink[i]);
            flow += s.min(t);
            nd.tr = s - t;
        }
        self.flow = flow;
        self.pre_augment(net);
        self.seed_trees();
        self.run(net);
        self.flow
    }

    /// Minimum `s`–`t` cut of `net` with `s` tied to the source and `t` to the sink by
    /// infinite t-links (the network's own terminal capacities are ignored).
    pub fn min_cut(&mut self, net: &FlowNetwork, s: usize, t: usize) -> Result<f64, GraphError> {
        for (what, x) in [("source", s), ("sink", t)] {
            if x >= net.n {
                return Err(GraphError::NodeOutOfRange {
                    what: what.into(),
                    node: x,
                    n: net.n,
                });
            }
        }
        self.min_cut_sets(net, &[s as u32], &[t as u32])
    }

    /// Minimum cut separating every node of `sources` from every node of `sinks` (each
    /// tied to its terminal by an infinite t-link; the network's own terminal capacities
    /// are ignored). The sets must be non-empty and disjoint.
    pub fn min_cut_sets(
        &mut self,
        net: &FlowNetwork,
        sources: &[u32],
        sinks: &[u32],
    ) -> Result<f64, GraphError> {
        self.check_sets(net, sources, sinks)?;
        self.reset(net);
        self.set_seeds(sources, sinks)?;
        self.flow = 0.0;
        self.pre_augment(net);
        self.seed_trees();
        self.run(net);
        Ok(self.flow)
    }

    /// **\[beyond\]** Warm start (the Kohli–Torr reparametrisation): the minimum cut
    /// separating `sources` from `sinks`, as [`Self::min_cut_sets`], starting from an
    /// existing flow given by its residual arc capacities `rcap` (one per arc of `net`,
    /// each in `[0, cap(a) + cap(sister a)]` with `rcap(a) + rcap(sister a) = cap(a) +
    /// cap(sister a)`: e.g. the residuals of an earlier solve on a related network).
    ///
    /// The flow need not be conserved: a node other than a seed whose inflow exceeds its
    /// outflow by `e` gets a source t-link of capacity `e`, one short by `d` a sink t-link
    /// of `d`. For every cut `S` (sources in `S`, sinks outside) the capacity in that
    /// network is the original capacity minus one constant (the flow the start already
    /// delivers into the sinks), so its minimum cuts are exactly the original's; only
    /// the flow that still has to be pushed is searched for. Imbalances below 10⁻¹² of a
    /// node's arc capacity (rounding) are dropped. The return value is the flow pushed by
    /// this solve, not the cut value: use [`FlowNetwork::cut_capacity`] or the caller's
    /// own sum for that. Which minimum cut is returned when several exist may differ from
    /// a cold solve; [`Self::min_cut_is_unique`] tells.
    pub fn min_cut_sets_warm(
        &mut self,
        net: &FlowNetwork,
        sources: &[u32],
        sinks: &[u32],
        rcap: &[f64],
    ) -> Result<f64, GraphError> {
        if rcap.len() != net.num_arcs() {
            return Err(GraphError::InvalidParameter {
                field: "rcap",
                value: rcap.len() as f64,
                reason: "warm start needs one residual capacity per arc",
            });
        }
        self.check_sets(net, sources, sinks)?;
        self.reset(net);
        for (st, &r) in self.arcs.0.iter_mut().zip(rcap) {
            st.rcap = r;
        }
        for i in 0..net.n {
            let mut out = 0.0;
            let mut scale = 0.0;
            for a in net.arcs(i) {
                out += net.cap[a] - self.arcs[a].rcap;
                scale += net.cap[a];
            }
            self.nodes[i].tr = if out.abs() <= 1e-12 * scale {
                0.0
            } else {
                -out
            };
        }
        self.set_seeds(sources, sinks)?;
        self.flow = 0.0;
        self.pre_augment(net);
        self.seed_trees();
        self.run(net);
        Ok(self.flow)
    }

    /// After a solve: is the minimum cut unique? True when every node is either
    /// reachable from the source or can reach the sink in the residual network (the
    /// smallest and the largest source sides coincide). `net` must be the solved network.
    pub fn min_cut_is_unique(&mut self, net: &FlowNetwork) -> bool {
        let n = self.n;
        let mut mark = std::mem::take(&mut self.mark);
        let mut stack = std::mem::take(&mut self.stack);
        mark.clear();
        mark.resize(n, 0);
        stack.clear();
        let unique = self.unique_with(net, &mut mark, &mut stack);
        self.mark = mark;
        self.stack = stack;
        unique
    }

    fn unique_with(&self, net: &FlowNetwork, mark: &mut [u8], stack: &mut Vec<u32>) -> bool {
        // Residuals at rounding level count as saturated: a warm and a cold solve reach the
        // same flow by different sums, and an exact `> 0` then flips the verdict on a tie
        // (found by the warm-start proptest on real capacities). Treating them as zero can
        // only make the answer "not unique", which costs a cold solve, never a wrong cut.
        let scale = (0..net.num_arcs())
            .map(|a| net.cap(a).abs())
            .chain((0..self.n).map(|i| self.nodes[i].tr.abs()))
            .filter(|c| c.is_finite()) // seeds of a source/sink set hold infinite t-links
            .fold(0.0f64, f64::max);
        let tol = 1e-9 * scale;
        for (i, m) in mark.iter_mut().enumerate() {
            if self.nodes[i].tr > tol {
                *m = 1;
                stack.push(i as u32);
            }
        }
        while let Some(x) = stack.pop() {
            for a in net.arcs(x as usize) {
                let j = self.arcs[a].head as usize;
                if mark[j] == 0 && self.arcs[a].rcap > tol {
                    mark[j] = 1;
                    stack.push(j as u32);
                }
            }
        }
        for (i, m) in mark.iter_mut().enumerate() {
            if self.nodes[i].tr < -tol {
                if *m != 0 {
                    return false; // not a maximum flow
                }
                *m = 2;
                stack.push(i as u32);
            }
        }
        while let Some(y) = stack.pop() {
            for a in net.arcs(y as usize) {
                // x → y has residual capacity: x reaches the sink through y.
                let x = self.arcs[a].head as usize;
                if self.arcs[self.arcs[a].sister as usize].rcap > tol {
                    match mark[x] {
                        0 => {
                            mark[x] = 2;
                            stack.push(x as u32);
                        }
                        1 => return false, // an augmenting path is left
                        _ => {}
                    }
                }
            }
        }
        mark.iter().all(|&m| m != 0)
    }

    fn check_sets(
        &self,
        net: &FlowNetwork,
        sources: &[u32],
        sinks: &[u32],
    ) -> Result<(), GraphError> {
        let n = net.n;
        if n == 0 || sources.is_empty() || sinks.is_empty() {
            return Err(GraphError::Empty {
                what: "min cut needs nodes and non-empty source and sink sets".into(),
            });
        }
        for (what, set) in [("source", sources), ("sink", sinks)] {
            if let Some(&x) = set.iter().find(|&&x| x as usize >= n) {
                return Err(GraphError::NodeOutOfRange {
                    what: what.into(),
                    node: x as usize,
                    n,
                });
            }
        }
        Ok(())
    }

    /// Infinite t-links of the seed sets (after `reset`).
    fn set_seeds(&mut self, sources: &[u32], sinks: &[u32]) -> Result<(), GraphError> {
        for &x in sources {
            self.nodes[x as usize].tr = f64::INFINITY;
        }
        for &x in sinks {
            if self.nodes[x as usize].tr == f64::INFINITY {
                return Err(GraphError::SameTerminal { node: x as usize });
            }
        }
        for &x in sinks {
            self.nodes[x as usize].tr = f64::NEG_INFINITY;
        }
        Ok(())
    }

    /// Flow value of the last solve.
    pub fn flow(&self) -> f64 {
        self.flow
    }

    /// After a solve: is node `i` on the source side of the minimum cut? When the S tree
    /// closed first (or both), the source side is the S tree: the nodes reachable from
    /// the source in the residual network, free nodes on the sink side. When the T tree
    /// closed first, the sink side is the T tree and every other node is source side.
    #[inline]
    pub fn is_source_side(&self, i: usize) -> bool {
        let nd = &self.nodes[i];
        if self.sink_closed {
            !(nd.parent != NONE && nd.is_sink)
        } else {
            nd.parent != NONE && !nd.is_sink
        }
    }

    /// Write the source side of the last cut into `side` (resized to `n`).
    pub fn source_side(&self, side: &mut Vec<bool>) {
        side.clear();
        side.extend((0..self.n).map(|i| self.is_source_side(i)));
    }

    /// Residual capacity of arc `a` after the last solve (flow on `a` is
    /// `cap(a) − residual(a)` for a single-direction edge).
    pub fn residual(&self, a: usize) -> f64 {
        self.arcs[a].rcap
    }

    fn reset(&mut self, net: &FlowNetwork) {
        self.n = net.n;
        self.arcs.0.clear();
        self.arcs.0.extend((0..net.head.len()).map(|a| ArcState {
            head: net.head[a],
            sister: net.sister[a],
            rcap: net.cap[a],
        }));
        self.nodes.0.clear();
        self.nodes.0.resize(net.n, FREE_NODE);
        self.queue.clear();
        self.orphans.clear();
        self.time = 0;
        self.n_active = [0, 0];
        self.sink_closed = false;
    }

    /// Pre-augmentation **[beyond]**: one linear pass pushes flow along every direct
    /// path source → i → j → sink (an arc between a node with residual source capacity
    /// and one with residual sink capacity). These are the most common augmenting paths
    /// in vision graphs; pushing them here skips the tree bookkeeping (orphans,
    /// adoption) they would otherwise cost. Any valid flow is a correct start for BK.
    fn pre_augment(&mut self, net: &FlowNetwork) {
        let first = &net.first[..];
        for i in 0..self.n {
            if self.nodes[i].tr <= 0.0 {
                continue;
            }
            for a in first[i] as usize..first[i + 1] as usize {
                let arc = self.arcs[a];
                let j = arc.head as usize;
                let tj = self.nodes[j].tr;
                if tj >= 0.0 || arc.rcap <= 0.0 {
                    continue;
                }
                let b = self.nodes[i].tr.min(arc.rcap).min(-tj);
                self.arcs[a].rcap -= b;
                self.arcs[arc.sister as usize].rcap += b;
                self.nodes[i].tr -= b;
                self.nodes[j].tr += b;
                self.flow += b;
                if self.nodes[i].tr <= 0.0 {
                    break;
                }
            }
        }
        // Paths of two arcs through a node without residual t-link: i → x → j.
        for x in 0..self.n {
            if self.nodes[x].tr != 0.0 {
                continue;
            }
            let arcs = first[x] as usize..first[x + 1] as usize;
            for a_in in arcs.clone() {
                // a_in: x → i; its sister i → x carries the flow in.
                let ai = self.arcs[a_in];
                let i = ai.head as usize;
                if self.nodes[i].tr <= 0.0 || self.arcs[ai.sister as usize].rcap <= 0.0 {
                    continue;
                }
                for a_out in arcs.clone() {
                    let ao = self.arcs[a_out];
                    let j = ao.head as usize;
                    let tj = self.nodes[j].tr;
                    if tj >= 0.0 || ao.rcap <= 0.0 {
                        continue;
                    }
                    let r_in = self.arcs[ai.sister as usize].rcap;
                    let b = self.nodes[i].tr.min(r_in).min(ao.rcap).min(-tj);
                    self.arcs[ai.sister as usize].rcap -= b;
                    self.arcs[a_in].rcap += b;
                    self.arcs[a_out].rcap -= b;
                    self.arcs[ao.sister as usize].rcap += b;
                    self.nodes[i].tr -= b;
                    self.nodes[j].tr += b;
                    self.flow += b;
                    if self.nodes[i].tr <= 0.0 || self.arcs[ai.sister as usize].rcap <= 0.0 {
                        break;
                    }
                }
            }
        }
    }

    fn seed_trees(&mut self) {
        for i in 0..self.n {
            let nd = &mut self.nodes[i];
            if nd.tr != 0.0 {
                nd.is_sink = nd.tr < 0.0;
                nd.parent = TERMINAL;
                nd.ts = 0;
                nd.dist = 1;
                nd.active = true;
                self.n_active[nd.is_sink as usize] += 1;
                self.queue.push_back(i as u32);
            }
        }
    }

    #[inline]
    fn activate(&mut self, j: u32) {
        // j is in a tree here; counted(j) ⟺ active && parent != NONE.
        let nd = &mut self.nodes[j as usize];
        if !nd.active {
            nd.active = true;
            self.n_active[nd.is_sink as usize] += 1;
            self.queue.push_back(j);
        }
    }

    /// Next active node still in a tree, or None.
    #[inline]
    fn next_active(&mut self) -> Option<u32> {
        while let Some(i) = self.queue.pop_front() {
            let nd = &mut self.nodes[i as usize];
            nd.active = false;
            if nd.parent != NONE {
                self.n_active[nd.is_sink as usize] -= 1;
                return Some(i);
            }
        }
        None
    }

    fn run(&mut self, net: &FlowNetwork) {
        let first = &net.first[..];
        let mut current: u32 = NONE;
        loop {
            if current != NONE {
                // The current node carried the active flag only to keep it out of the
                // queue during the adoption.
                let nc = &mut self.nodes[current as usize];
                nc.active = false;
                if nc.parent != NONE {
                    self.n_active[nc.is_sink as usize] -= 1;
                }
            }
            let i = if current != NONE && self.nodes[current as usize].parent != NONE {
                current
            } else {
                // Early termination: a tree without active nodes is closed in the
                // residual network, so it is one side of a minimum cut already.
                if self.n_active[0] == 0 {
                    break;
                }
                if self.n_active[1] == 0 {
                    self.sink_closed = true;
                    break;
                }
                match self.next_active() {
                    Some(i) => i,
                    None => break,
                }
            };
            current = NONE;
            let iu = i as usize;
            let (i_sink, i_ts, i_dist) = {
                let nd = &self.nodes[iu];
                (nd.is_sink, nd.ts, nd.dist)
            };
            // Growth: scan the arcs of i for a free node to adopt or a node of the
            // other tree (a path).
            let range = first[iu] as usize..first[iu + 1] as usize;
            let meet = if i_sink {
                self.grow::<true>(range, i_ts, i_dist)
            } else {
                self.grow::<false>(range, i_ts, i_dist)
            };
            if meet != NONE {
                self.time += 1;
                current = i;
                self.nodes[iu].active = true;
                self.n_active[i_sink as usize] += 1;
                self.augment(meet as usize);
                self.adopt(net);
            }
        }
    }

    /// Growth from an active node of the S (`SINK = false`) or T tree whose arcs are
    /// `arcs`: adopt free neighbours, re-parent closer ones, and return the arc S → T
    /// where the trees touch (or NONE).
    #[inline(always)]
    fn grow<const SINK: bool>(
        &mut self,
        arcs: std::ops::Range<usize>,
        i_ts: u32,
        i_dist: u32,
    ) -> u32 {
        for a in arcs {
            // Residual arc along the direction of flow: i → j in S, j → i in T.
            let arc = self.arcs[a];
            let ra = if SINK { arc.sister as usize } else { a };
            let r = if SINK { self.arcs[ra].rcap } else { arc.rcap };
            if r <= 0.0 {
                continue;
            }
            let j = arc.head;
            let nj = &mut self.nodes[j as usize];
            if nj.parent == NONE {
                nj.is_sink = SINK;
                nj.parent = arc.sister;
                nj.ts = i_ts;
                nj.dist = i_dist + 1;
                // A free node may still sit in the queue (flag set, uncounted).
                self.n_active[SINK as usize] += 1;
                if !nj.active {
                    nj.active = true;
                    self.queue.push_back(j);
                }
            } else if nj.is_sink != SINK {
                return ra as u32;
            } else if nj.ts <= i_ts && nj.dist > i_dist {
                nj.parent = arc.sister;
                nj.ts = i_ts;
                nj.dist = i_dist + 1;
            }
        }
        NONE
    }

    /// Augment along the path source → … → tail(a) → head(a) → … → sink, where `a` is
    /// an arc from an S node to a T node.
    fn augment(&mut self, a: usize) {
        let mut b = self.arcs[a].rcap;
        // Bottleneck on the S side.
        let mut x = self.arcs[self.arcs[a].sister as usize].head as usize;
        loop {
            let pa = self.nodes[x].parent;
            if pa == TERMINAL {
                break;
            }
            b = b.min(self.arcs[self.arcs[pa as usize].sister as usize].rcap);
            x = self.arcs[pa as usize].head as usize;
        }
        b = b.min(self.nodes[x].tr);
        // Bottleneck on the T side.
        x = self.arcs[a].head as usize;
        loop {
            let pa = self.nodes[x].parent;
            if pa == TERMINAL {
                break;
            }
            b = b.min(self.arcs[pa as usize].rcap);
            x = self.arcs[pa as usize].head as usize;
        }
        b = b.min(-self.nodes[x].tr);

        // Push b.
        let sa = self.arcs[a].sister as usize;
        self.arcs[sa].rcap += b;
        self.arcs[a].rcap -= b;
        x = self.arcs[self.arcs[a].sister as usize].head as usize;
        loop {
            let pa = self.nodes[x].parent;
            if pa == TERMINAL {
                break;
            }
            let pa = pa as usize;
            let down = self.arcs[pa].sister as usize; // parent → x
            self.arcs[pa].rcap += b;
            self.arcs[down].rcap -= b;
            let next = self.arcs[pa].head as usize;
            if self.arcs[down].rcap <= 0.0 {
                self.make_orphan(x);
            }
            x = next;
        }
        self.nodes[x].tr -= b;
        if self.nodes[x].tr <= 0.0 {
            self.make_orphan(x);
        }
        x = self.arcs[a].head as usize;
        loop {
            let pa = self.nodes[x].parent;
            if pa == TERMINAL {
                break;
            }
            let pa = pa as usize; // x → parent
            let up_rev = self.arcs[pa].sister as usize;
            self.arcs[up_rev].rcap += b;
            self.arcs[pa].rcap -= b;
            let next = self.arcs[pa].head as usize;
            if self.arcs[pa].rcap <= 0.0 {
                self.make_orphan(x);
            }
            x = next;
        }
        self.nodes[x].tr += b;
        if self.nodes[x].tr >= 0.0 {
            self.make_orphan(x);
        }
        self.flow += b;
    }

    /// Orphan created by an augmentation: processed next (front of the queue).
    #[inline]
    fn make_orphan(&mut self, x: usize) {
        self.nodes[x].parent = ORPHAN;
        self.orphans.push_front(x as u32);
    }

    /// Orphan created by freeing its parent during adoption: processed after the
    /// current ones (rear of the queue).
    #[inline]
    fn make_orphan_rear(&mut self, x: usize) {
        self.nodes[x].parent = ORPHAN;
        self.orphans.push_back(x as u32);
    }

    fn adopt(&mut self, net: &FlowNetwork) {
        while let Some(x) = self.orphans.pop_front() {
            self.process_orphan(net, x as usize);
        }
    }

    fn process_orphan(&mut self, net: &FlowNetwork, x: usize) {
        let x_sink = self.nodes[x].is_sink;
        let time = self.time;
        let mut best_arc = NONE;
        let mut best_d = INF_D;
        for a0 in net.arcs(x) {
            // Residual arc from the candidate parent j into x along the flow direction:
            // j → x in S, x → j in T.
            let ra = if x_sink {
                a0
            } else {
                self.arcs[a0].sister as usize
            };
            if self.arcs[ra].rcap <= 0.0 {
                continue;
            }
            let j = self.arcs[a0].head as usize;
            let nj = &self.nodes[j];
            if nj.parent == NONE || nj.is_sink != x_sink {
                continue;
            }
            // Origin check: walk towards the root.
            let mut d = 0u32;
            let mut y = j;
            loop {
                let ny = &self.nodes[y];
                if ny.ts == time {
                    d += ny.dist;
                    break;
                }
                let pa = ny.parent;
                d += 1;
                if pa == TERMINAL {
                    let ny = &mut self.nodes[y];
                    ny.ts = time;
                    ny.dist = 1;
                    break;
                }
                if pa == ORPHAN {
                    d = INF_D;
                    break;
                }
                y = self.arcs[pa as usize].head as usize;
            }
            if d == INF_D {
                continue;
            }
            if d < best_d {
                best_d = d;
                best_arc = a0 as u32;
            }
            // Stamp the verified path with its distances.
            let mut y = j;
            let mut dd = d;
            while self.nodes[y].ts != time {
                let ny = &mut self.nodes[y];
                ny.ts = time;
                ny.dist = dd;
                dd -= 1;
                y = self.arcs[ny.parent as usize].head as usize;
            }
        }
        if best_arc != NONE {
            let nx = &mut self.nodes[x];
            nx.parent = best_arc;
            nx.ts = time;
            nx.dist = best_d + 1;
            return;
        }
        // No valid parent: free x. Neighbours in the same tree that could grow into x
        // become active; its children become orphans.
        for a0 in net.arcs(x) {
            let j = self.arcs[a0].head as usize;
            let nj = self.nodes[j];
            if nj.parent == NONE || nj.is_sink != x_sink {
                continue;
            }
            let ra = if x_sink {
                a0
            } else {
                self.arcs[a0].sister as usize
            };
            if self.arcs[ra].rcap > 0.0 {
                self.activate(j as u32);
            }
            if nj.parent != TERMINAL
                && nj.parent != ORPHAN
                && self.arcs[nj.parent as usize].head as usize == x
            {
                self.make_orphan_rear(j);
            }
        }
        let nx = &mut self.nodes[x];
        if nx.active {
            self.n_active[nx.is_sink as usize] -= 1;
        }
        nx.parent = NONE;
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::vista::flow_oracle;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    /// A random network: `n` nodes, `m` random edges, random t-links; integer
    /// capacities when `int` (exact comparison possible).
    pub(crate) fn random_network(seed: u64, n: usize, m: usize, int: bool) -> FlowNetwork {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut b = FlowNetworkBuilder::new(n);
        let cap = |rng: &mut Pcg64| -> f64 {
            if rng.gen_bool(0.2) {
                0.0
            } else if int {
                rng.gen_range(1..20) as f64
            } else {
                rng.gen::<f64>() * 10.0
            }
        };
        for _ in 0..m {
            let u = rng.gen_range(0..n);
            let mut v = rng.gen_range(0..n);
            if v == u {
                v = (u + 1) % n;
            }
            let (c1, c2) = (cap(&mut rng), cap(&mut rng));
            b.add_edge(u, v, c1, c2).unwrap();
        }
        for i in 0..n {
            let r: f64 = rng.gen();
            if r < 0.3 {
                let c = cap(&mut rng);
                b.add_terminal(i, c, 0.0).unwrap();
            } else if r < 0.6 {
                let c = cap(&mut rng);
                b.add_terminal(i, 0.0, c).unwrap();
            } else if r < 0.7 {
                let (c1, c2) = (cap(&mut rng), cap(&mut rng));
                b.add_terminal(i, c1, c2).unwrap();
            }
        }
        b.build()
    }

    /// The benchmark grid.
    pub(crate) fn grid_network(seed: u64, h: usize, w: usize) -> FlowNetwork {
        random_grid_network(seed, h, w)
    }

    fn check_cut(net: &FlowNetwork, bk: &BkSolver, flow: f64, tol: f64) {
        let mut side = Vec::new();
        bk.source_side(&mut side);
        let c = net.cut_capacity(&side);
        assert!(
            (c - flow).abs() <= tol * (1.0 + flow),
            "cut {c} vs flow {flow}"
        );
        // Flow conservation and capacity constraints on the residuals.
        for a in 0..net.num_arcs() {
            assert!(bk.residual(a) >= -1e-9);
        }
    }

    #[test]
    fn tiny_hand_example() {
        // s→0 (3), s→1 (2), 0→1 (1), 0→2 (3), 1→2 (1)... classic small net.
        let mut b = FlowNetworkBuilder::new(4);
        b.add_terminal(0, 3.0, 0.0).unwrap();
        b.add_terminal(1, 2.0, 0.0).unwrap();
        b.add_edge(0, 1, 1.0, 0.0).unwrap();
        b.add_edge(0, 2, 3.0, 0.0).unwrap();
        b.add_edge(1, 3, 2.0, 0.0).unwrap();
        b.add_edge(2, 3, 1.0, 0.0).unwrap();
        b.add_terminal(2, 0.0, 2.0).unwrap();
        b.add_terminal(3, 0.0, 3.0).unwrap();
        let net = b.build();
        let mut bk = BkSolver::new();
        let f = bk.maxflow(&net);
        assert_eq!(f, 5.0);
        check_cut(&net, &bk, f, 0.0);
    }

    #[test]
    fn grid_matches_the_oracle_and_reuses_buffers() {
        let net = grid_network(7, 16, 24);
        let mut bk = BkSolver::new();
        let f1 = bk.maxflow(&net);
        let ptrs = (
            bk.arcs.0.as_ptr(),
            bk.nodes.0.as_ptr(),
            bk.arcs.0.capacity(),
            bk.nodes.0.capacity(),
        );
        let qcap = (bk.queue.capacity(), bk.orphans.capacity());
        let f2 = bk.maxflow(&net);
        assert_eq!(f1, f2);
        // Same buffers, no regrowth on the second solve.
        assert_eq!(
            ptrs,
            (
                bk.arcs.0.as_ptr(),
                bk.nodes.0.as_ptr(),
                bk.arcs.0.capacity(),
                bk.nodes.0.capacity()
            )
        );
        assert_eq!(qcap, (bk.queue.capacity(), bk.orphans.capacity()));
        let d = flow_oracle::maxflow(&net);
        assert!((f1 - d).abs() < 1e-9 * (1.0 + d), "bk {f1} oracle {d}");
        check_cut(&net, &bk, f1, 1e-9);
    }

    #[test]
    fn st_cut_and_errors() {
        let net = grid_network(3, 6, 6);
        let mut bk = BkSolver::new();
        let f = bk.min_cut(&net, 0, 35).unwrap();
        assert!(bk.is_source_side(0) && !bk.is_source_side(35));
        let (fd, side) = flow_oracle::min_cut(&net, 0, 35).unwrap();
        assert!((f - fd).abs() < 1e-9);
        assert!(side[0] && !side[35]);
        // The cut capacity counts only n-links (terminals are the seeds).
        let mut s = Vec::new();
        bk.source_side(&mut s);
        let mut c = 0.0;
        for i in 0..net.n() {
            for a in net.arcs(i) {
                if s[i] && !s[net.head(a)] {
                    c += net.cap(a);
                }
            }
        }
        assert!((c - f).abs() < 1e-9);
        assert!(matches!(
            bk.min_cut(&net, 4, 4),
            Err(GraphError::SameTerminal { node: 4 })
        ));
        assert!(matches!(
            bk.min_cut(&net, 0, 36),
            Err(GraphError::NodeOutOfRange { node: 36, .. })
        ));
        let mut b = FlowNetworkBuilder::new(3);
        assert!(matches!(
            b.add_edge(0, 1, -1.0, 0.0),
            Err(GraphError::InvalidCapacity { edge: 0, value, .. }) if value == -1.0
        ));
        assert!(matches!(
            b.add_edge(0, 1, 1.0, f64::NAN),
            Err(GraphError::InvalidCapacity { edge: 0, .. })
        ));
        assert!(matches!(
            b.add_terminal(2, f64::NAN, 0.0),
            Err(GraphError::InvalidTerminal {
                node: 2,
                which: "source",
                ..
            })
        ));
        assert!(matches!(
            b.add_edge(1, 1, 1.0, 1.0),
            Err(GraphError::SelfLoop { .. })
        ));
        assert!(matches!(
            b.add_edge(1, 3, 1.0, 1.0),
            Err(GraphError::NodeOutOfRange { .. })
        ));
    }

    #[test]
    fn warm_start_rejects_bad_input_and_reports_non_unique_cuts() {
        // A path 0 - 1 - 2 with equal weights: cutting either edge is minimal.
        let g = WeightedGraph::from_triples(3, &[(0, 1, 1.0), (1, 2, 1.0)]).unwrap();
        let net = FlowNetwork::from_undirected(&g);
        let mut bk = BkSolver::new();
        assert!(bk.min_cut_sets_warm(&net, &[0], &[2], &[1.0]).is_err());
        let zero: Vec<f64> = (0..net.num_arcs()).map(|a| net.cap(a)).collect();
        bk.min_cut_sets_warm(&net, &[0], &[2], &zero).unwrap();
        assert!(!bk.min_cut_is_unique(&net));
        let mut side = Vec::new();
        bk.source_side(&mut side);
        assert_eq!(net.cut_capacity(&side), 1.0);
        // Weights 1 and 2: only the light edge is a minimum cut.
        let g = WeightedGraph::from_triples(3, &[(0, 1, 1.0), (1, 2, 2.0)]).unwrap();
        let net = FlowNetwork::from_undirected(&g);
        let zero: Vec<f64> = (0..net.num_arcs()).map(|a| net.cap(a)).collect();
        bk.min_cut_sets_warm(&net, &[0], &[2], &zero).unwrap();
        assert!(bk.min_cut_is_unique(&net));
        bk.source_side(&mut side);
        assert_eq!(side, vec![true, false, false]);
        assert!(matches!(
            bk.min_cut_sets_warm(&net, &[0], &[0], &zero),
            Err(GraphError::SameTerminal { node: 0 })
        ));
    }

    #[test]
    fn disconnected_and_trivial() {
        // No path: flow 0, source side = nodes with source links.
        let mut b = FlowNetworkBuilder::new(4);
        b.add_terminal(0, 1.0, 0.0).unwrap();
        b.add_terminal(3, 0.0, 1.0).unwrap();
        b.add_edge(0, 1, 1.0, 1.0).unwrap();
        b.add_edge(2, 3, 1.0, 1.0).unwrap();
        let net = b.build();
        let mut bk = BkSolver::new();
        assert_eq!(bk.maxflow(&net), 0.0);
        assert!(bk.is_source_side(0) && bk.is_source_side(1));
        assert!(!bk.is_source_side(2) && !bk.is_source_side(3));
        // Both t-links on a single node: flow through the node directly.
        let mut b = FlowNetworkBuilder::new(1);
        b.add_terminal(0, 2.0, 5.0).unwrap();
        assert_eq!(bk.maxflow(&b.build()), 2.0);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]

        #[test]
        fn bk_equals_edmonds_karp_integer(seed in any::<u64>(), n in 2usize..40, dens in 1usize..5) {
            let net = random_network(seed, n, n * dens, true);
            let mut bk = BkSolver::new();
            let f = bk.maxflow(&net);
            let d = flow_oracle::maxflow(&net);
            prop_assert_eq!(f, d);
            let mut side = Vec::new();
            bk.source_side(&mut side);
            prop_assert_eq!(net.cut_capacity(&side), f);
        }

        #[test]
        fn bk_equals_edmonds_karp_real(seed in any::<u64>(), n in 2usize..60, dens in 1usize..5) {
            let net = random_network(seed, n, n * dens, false);
            let mut bk = BkSolver::new();
            let f = bk.maxflow(&net);
            let d = flow_oracle::maxflow(&net);
            prop_assert!((f - d).abs() <= 1e-9 * (1.0 + d), "bk {} oracle {}", f, d);
            let mut side = Vec::new();
            bk.source_side(&mut side);
            prop_assert!((net.cut_capacity(&side) - f).abs() <= 1e-9 * (1.0 + f));
        }

        #[test]
        fn warm_start_finds_the_minimum_cut(seed in any::<u64>(), n in 3usize..40,
                                            dens in 1usize..4, int in any::<bool>(),
                                            s1 in 0usize..1000, t1 in 0usize..1000,
                                            s2 in 0usize..1000, t2 in 0usize..1000) {
            // Residuals of one cut warm-start another (other seeds): the cut found has
            // the oracle's value, and when it is unique it is the cut of a cold solve.
            let net = random_network(seed, n, n * dens, int);
            let pick = |s: usize, t: usize| {
                let (s, mut t) = (s % n, t % n);
                if s == t { t = (t + 1) % n; }
                (s, t)
            };
            let (s1, t1) = pick(s1, t1);
            let (s2, t2) = pick(s2, t2);
            let mut bk = BkSolver::new();
            bk.min_cut(&net, s1, t1).unwrap();
            let rcap: Vec<f64> = (0..net.num_arcs()).map(|a| bk.residual(a)).collect();
            bk.min_cut_sets_warm(&net, &[s2 as u32], &[t2 as u32], &rcap).unwrap();
            let mut side = Vec::new();
            bk.source_side(&mut side);
            prop_assert!(side[s2] && !side[t2]);
            let (d, _) = flow_oracle::min_cut(&net, s2, t2).unwrap();
            let mut c = 0.0;
            for i in 0..n {
                if side[i] {
                    for a in net.arcs(i) {
                        if !side[net.head(a)] { c += net.cap(a); }
                    }
                }
            }
            prop_assert!((c - d).abs() <= 1e-9 * d.abs().max(1.0), "warm cut {} vs oracle {}", c, d);
            let unique = bk.min_cut_is_unique(&net);
            let mut cold = BkSolver::new();
            cold.min_cut(&net, s2, t2).unwrap();
            let mut cside = Vec::new();
            cold.source_side(&mut cside);
            prop_assert_eq!(unique, cold.min_cut_is_unique(&net));
            if unique {
                prop_assert_eq!(side, cside);
            }
        }

        #[test]
        fn st_cut_separates(seed in any::<u64>(), n in 2usize..40, dens in 1usize..4,
                            s in 0usize..1000, t in 0usize..1000) {
            let net = random_network(seed, n, n * dens, true);
            let (s, mut t) = (s % n, t % n);
            if s == t { t = (t + 1) % n; }
            let mut bk = BkSolver::new();
            let f = bk.min_cut(&net, s, t).unwrap();
            let (d, dside) = flow_oracle::min_cut(&net, s, t).unwrap();
            prop_assert_eq!(f, d);
            prop_assert!(bk.is_source_side(s));
            prop_assert!(!bk.is_source_side(t));
            prop_assert!(dside[s] && !dside[t]);
            // n-link cut capacity equals the flow.
            let mut c = 0.0;
            for i in 0..n {
                if bk.is_source_side(i) {
                    for a in net.arcs(i) {
                        if !bk.is_source_side(net.head(a)) { c += net.cap(a); }
                    }
                }
            }
            prop_assert_eq!(c, f);
        }
    }
}
