//! Affinity graph over a log-polar grid, and the undirected weighted graph that the
//! segmentation (max-flow in [`crate::vista::maxflow`], k-partition in
//! [`crate::vista::partition`]) works on.
//!
//! # Grid layout
//! A log-polar grid has `rings × wedges` sectors. Node `p = ring * wedges + wedge`
//! (row-major, ring-major), the same order as the `intensity` / `disparity` slices the
//! foveation produces.
//!
//! # Edges
//! * wedge neighbours: `(r, w) – (r, (w + 1) mod wedges)`: wedges wrap around, so every ring
//!   is a cycle. With `wedges == 2` the two wedges are joined by one edge (not two); with
//!   `wedges == 1` there are no wedge edges.
//! * ring neighbours: `(r, w) – (r + 1, w)` for `r + 1 < rings` (rings do not wrap).
//!
//! # Capacity (affinity)
//! ```text
//! w_pq = exp(−(I_p − I_q)² / σ_I²) · D_pq
//! D_pq = exp(−(d_p − d_q)² / σ_d²)   if both sectors have a valid disparity
//! D_pq = missing_disparity            otherwise (default e^−1, see below)
//! ```
//! `σ_I` is in the units of `intensity` (grey levels for 8-bit images, default 16),
//! `σ_d` in the units of `disparity` (pixels, default 2). A sector without a valid
//! disparity (`NaN`, as the foveation marks it) carries no depth evidence; its edges
//! get the constant disparity factor `missing_disparity`. The default `e^−1` treats the
//! pair as if their disparities differed by exactly `σ_d`: neither glued together nor
//! separated by depth, so intensity decides. Set it to 1 to ignore depth for such
//! sectors entirely, or lower to make them easier to cut away.
//!
//! Capacities lie in `[0, 1]`; very dissimilar sectors can underflow to exactly 0,
//! which the max-flow and partition handle (the graph may then be disconnected).

use thiserror::Error;

/// Errors of the affinity graph, max-flow and partition code.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum GraphError {
    /// A graph (or grid) with no nodes.
    #[error("empty graph: {what}")]
    Empty {
        /// What was empty (e.g. "rings = 0").
        what: String,
    },
    /// An edge capacity that is negative, NaN or infinite.
    #[error("edge {edge} ({u}–{v}): invalid capacity {value} (must be finite and ≥ 0)")]
    InvalidCapacity {
        /// Edge index in insertion order.
        edge: usize,
        /// First endpoint.
        u: usize,
        /// Second endpoint.
        v: usize,
        /// The offending value.
        value: f64,
    },
    /// A terminal (t-link) capacity that is negative, NaN or infinite.
    #[error("node {node}: invalid {which} terminal capacity {value} (must be finite and ≥ 0)")]
    InvalidTerminal {
        /// Node index.
        node: usize,
        /// "source" or "sink".
        which: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A node index outside `0..n`.
    #[error("{what}: node {node} out of range (graph has {n} nodes)")]
    NodeOutOfRange {
        /// Where the index came from (e.g. "edge 3", "source").
        what: String,
        /// The index.
        node: usize,
        /// Number of nodes.
        n: usize,
    },
    /// An edge from a node to itself.
    #[error("edge {edge}: self-loop on node {node}")]
    SelfLoop {
        /// Edge index.
        edge: usize,
        /// The node.
        node: usize,
    },
    /// Source and sink are the same node (or a node is in both terminal sets).
    #[error("source and sink are the same node {node}")]
    SameTerminal {
        /// The node.
        node: usize,
    },
    /// More regions requested than there are nodes.
    #[error("k = {k} regions requested but the graph has only {n} nodes")]
    TooManyRegions {
        /// Requested number of regions.
        k: usize,
        /// Number of nodes.
        n: usize,
    },
    /// An input slice whose length does not match the grid.
    #[error("{field}: length {len}, expected {expected}")]
    LengthMismatch {
        /// Name of the input.
        field: &'static str,
        /// Its length.
        len: usize,
        /// Expected length.
        expected: usize,
    },
    /// A non-finite value where a finite one is required (e.g. NaN intensity).
    #[error("{field}[{index}] = {value} is not finite")]
    NonFinite {
        /// Name of the input.
        field: &'static str,
        /// Index in it.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A parameter outside its valid range.
    #[error("parameter {field} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is required.
        reason: &'static str,
    },
    /// A partition request without any stopping rule (neither `k` nor `max_cut`).
    #[error("partition needs a stopping rule: give k, max_cut, or both")]
    NoStoppingRule,
}

/// One undirected weighted edge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// First endpoint.
    pub u: u32,
    /// Second endpoint.
    pub v: u32,
    /// Capacity (affinity), finite and ≥ 0.
    pub w: f64,
}

/// One entry of a node's adjacency list.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Adj {
    /// Neighbour node.
    pub node: u32,
    /// Edge weight.
    pub w: f64,
    /// Index of the edge in [`WeightedGraph::edges`].
    pub edge: u32,
}

/// An undirected graph with non-negative edge weights, stored as an edge list plus a
/// CSR adjacency (each edge appears in both endpoints' lists). Parallel edges are
/// allowed (their weights add up in every cut); self-loops are rejected.
#[derive(Debug, Clone, Default)]
pub struct WeightedGraph {
    n: usize,
    edges: Vec<Edge>,
    start: Vec<u32>,
    adj: Vec<Adj>,
}

impl WeightedGraph {
    /// Build from `n` nodes and an edge list, validating every edge.
    pub fn new(n: usize, edges: Vec<Edge>) -> Result<Self, GraphError> {
        if n == 0 {
            return Err(GraphError::Empty {
                what: "graph has 0 nodes".into(),
            });
        }
        if n >= u32::MAX as usize {
            return Err(GraphError::InvalidParameter {
                field: "n",
                value: n as f64,
                reason: "must be below 2^32 - 1",
            });
        }
        for (k, e) in edges.iter().enumerate() {
            for x in [e.u, e.v] {
                if x as usize >= n {
                    return Err(GraphError::NodeOutOfRange {
                        what: format!("edge {k}"),
                        node: x as usize,
                        n,
                    });
                }
            }
            if e.u == e.v {
                return Err(GraphError::SelfLoop {
                    edge: k,
                    node: e.u as usize,
                });
            }
            if !(e.w.is_finite() && e.w >= 0.0) {
                return Err(GraphError::InvalidCapacity {
                    edge: k,
                    u: e.u as usize,
                    v: e.v as usize,
                    value: e.w,
                });
            }
        }
        let mut start = vec![0u32; n + 1];
        for e in &edges {
            start[e.u as usize + 1] += 1;
            start[e.v as usize + 1] += 1;
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        let mut fill: Vec<u32> = start[..n].to_vec();
        let blank = Adj {
            node: 0,
            w: 0.0,
            edge: 0,
        };
        let mut adj = vec![blank; 2 * edges.len()];
        for (k, e) in edges.iter().enumerate() {
            adj[fill[e.u as usize] as usize] = Adj {
                node: e.v,
                w: e.w,
                edge: k as u32,
            };
            fill[e.u as usize] += 1;
            adj[fill[e.v as usize] as usize] = Adj {
                node: e.u,
                w: e.w,
                edge: k as u32,
            };
            fill[e.v as usize] += 1;
        }
        Ok(Self {
            n,
            edges,
            start,
            adj,
        })
    }

    /// Build from `(u, v, w)` triples.
    pub fn from_triples(n: usize, triples: &[(usize, usize, f64)]) -> Result<Self, GraphError> {
        let mut edges = Vec::with_capacity(triples.len());
        for (k, &(u, v, w)) in triples.iter().enumerate() {
            for x in [u, v] {
                if x >= n {
                    return Err(GraphError::NodeOutOfRange {
                        what: format!("edge {k}"),
                        node: x,
                        n,
                    });
                }
            }
            edges.push(Edge {
                u: u as u32,
                v: v as u32,
                w,
            });
        }
        Self::new(n, edges)
    }

    /// Number of nodes.
    pub fn n(&self) -> usize {
        self.n
    }

    /// The edge list (insertion order).
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// Adjacency list of node `i`.
    #[inline]
    pub fn neighbours(&self, i: usize) -> &[Adj] {
        &self.adj[self.start[i] as usize..self.start[i + 1] as usize]
    }

    /// Total weight of the edges whose endpoints carry different labels.
    pub fn cut_weight(&self, labels: &[u32]) -> f64 {
        self.edges
            .iter()
            .filter(|e| labels[e.u as usize] != labels[e.v as usize])
            .map(|e| e.w)
            .sum()
    }

    /// Total weight of the edges between `side[u] == true` and `side[v] == false`.
    pub fn cut_weight_bool(&self, side: &[bool]) -> f64 {
        self.edges
            .iter()
            .filter(|e| side[e.u as usize] != side[e.v as usize])
            .map(|e| e.w)
            .sum()
    }
}

/// σ parameters of the affinity (see the module docs for the formula).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AffinityParams {
    /// Intensity scale σ_I (units of `intensity`), > 0. Default 16.
    pub sigma_i: f64,
    /// Disparity scale σ_d (pixels), > 0. Default 2.
    pub sigma_d: f64,
    /// Disparity factor for an edge with a sector lacking valid disparity, in `[0, 1]`.
    /// Default `e^−1` (as if the disparities differed by σ_d).
    pub missing_disparity: f64,
}

impl Default for AffinityParams {
    fn default() -> Self {
        Self {
            sigma_i: 16.0,
            sigma_d: 2.0,
            missing_disparity: (-1.0f64).exp(),
        }
    }
}

impl AffinityParams {
    /// Check σ > 0 (finite) and `missing_disparity ∈ [0, 1]`.
    pub fn validate(&self) -> Result<(), GraphError> {
        for (field, v) in [("sigma_i", self.sigma_i), ("sigma_d", self.sigma_d)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(GraphError::InvalidParameter {
                    field,
                    value: v,
                    reason: "must be finite and > 0",
                });
            }
        }
        let m = self.missing_disparity;
        if !(0.0..=1.0).contains(&m) {
            return Err(GraphError::InvalidParameter {
                field: "missing_disparity",
                value: m,
                reason: "must lie in [0, 1]",
            });
        }
        Ok(())
    }

    /// Affinity `w_pq` of two sectors; `d_p`/`d_q` NaN means "no valid disparity".
    #[inline]
    pub fn affinity(&self, i_p: f32, i_q: f32, d_p: f32, d_q: f32) -> f64 {
        let di = (i_p as f64 - i_q as f64) / self.sigma_i;
        let wi = (-di * di).exp();
        let wd = if d_p.is_nan() || d_q.is_nan() {
            self.missing_disparity
        } else {
            let dd = (d_p as f64 - d_q as f64) / self.sigma_d;
            (-dd * dd).exp()
        };
        wi * wd
    }
}

/// The affinity graph of a log-polar grid (see the module docs).
#[derive(Debug, Clone)]
pub struct AffinityGraph {
    /// Number of rings.
    pub rings: usize,
    /// Number of wedges.
    pub wedges: usize,
    /// The graph: node `ring * wedges + wedge`.
    pub graph: WeightedGraph,
}

impl AffinityGraph {
    /// Build the graph from per-sector `intensity` (finite) and `disparity`
    /// (`NaN` = no valid disparity; ±∞ is an error), both of length `rings * wedges`,
    /// ring-major.
    pub fn build(
        rings: usize,
        wedges: usize,
        intensity: &[f32],
        disparity: &[f32],
        params: &AffinityParams,
    ) -> Result<Self, GraphError> {
        if rings == 0 || wedges == 0 {
            return Err(GraphError::Empty {
                what: format!("log-polar grid {rings} rings × {wedges} wedges"),
            });
        }
        params.validate()?;
        let n = rings
            .checked_mul(wedges)
            .ok_or(GraphError::InvalidParameter {
                field: "rings * wedges",
                value: f64::INFINITY,
                reason: "overflows usize",
            })?;
        for (field, s) in [("intensity", intensity), ("disparity", disparity)] {
            if s.len() != n {
                return Err(GraphError::LengthMismatch {
                    field,
                    len: s.len(),
                    expected: n,
                });
            }
        }
        if let Some((index, &v)) = intensity.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(GraphError::NonFinite {
                field: "intensity",
                index,
                value: v as f64,
            });
        }
        if let Some((index, &v)) = disparity.iter().enumerate().find(|(_, v)| v.is_infinite()) {
            return Err(GraphError::NonFinite {
                field: "disparity",
                index,
                value: v as f64,
            });
        }
        let mut edges = Vec::with_capacity(2 * n);
        let mut push = |p: usize, q: usize| {
            edges.push(Edge {
                u: p as u32,
                v: q as u32,
                w: params.affinity(intensity[p], intensity[q], disparity[p], disparity[q]),
            });
        };
        for r in 0..rings {
            for w in 0..wedges {
                let p = r * wedges + w;
                // Wedge neighbour with wrap-around (one edge for 2 wedges, none for 1).
                if wedges > 2 || (wedges == 2 && w == 0) {
                    push(p, r * wedges + (w + 1) % wedges);
                }
                if r + 1 < rings {
                    push(p, p + wedges);
                }
            }
        }
        Ok(Self {
            rings,
            wedges,
            graph: WeightedGraph::new(n, edges)?,
        })
    }

    /// Node index of sector `(ring, wedge)`.
    #[inline]
    pub fn node(&self, ring: usize, wedge: usize) -> usize {
        ring * self.wedges + wedge
    }

    /// `(ring, wedge)` of node `p`.
    #[inline]
    pub fn ring_wedge(&self, p: usize) -> (usize, usize) {
        (p / self.wedges, p % self.wedges)
    }
}

/// An `h × w` 4-connected grid graph with U(0, 1) edge weights (Pcg64, `seed`; per node
/// in row-major order: right edge, then down edge). The partition benchmark graph.
#[doc(hidden)] // test and bench fixture
pub fn random_grid_graph(seed: u64, h: usize, w: usize) -> WeightedGraph {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut edges = Vec::with_capacity(2 * h * w);
    for y in 0..h {
        for x in 0..w {
            let p = (y * w + x) as u32;
            if x + 1 < w {
                edges.push(Edge {
                    u: p,
                    v: p + 1,
                    w: rng.gen(),
                });
            }
            if y + 1 < h {
                edges.push(Edge {
                    u: p,
                    v: p + w as u32,
                    w: rng.gen(),
                });
            }
        }
    }
    WeightedGraph::new(h * w, edges).expect("valid grid")
}

/// A synthetic foveated scene for tests and benchmarks: per-sector `(intensity,
/// disparity)` of length `rings * wedges`. A far background (disparity ≈ 2 px,
/// intensity varying slowly with the wedge) with `blobs` obstacles: patches of rings ×
/// wedges with their own intensity and a larger disparity; grey-level noise ±4,
/// disparity noise ±0.2 px, 15 % of sectors without valid disparity (NaN).
#[doc(hidden)] // test and bench fixture
pub fn synthetic_sectors(
    rings: usize,
    wedges: usize,
    blobs: usize,
    seed: u64,
) -> (Vec<f32>, Vec<f32>) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let n = rings * wedges;
    let mut i = vec![0f32; n];
    let mut d = vec![2f32; n];
    for w in 0..wedges {
        let base = 90.0 + 30.0 * (std::f32::consts::TAU * w as f32 / wedges.max(1) as f32).sin();
        for r in 0..rings {
            i[r * wedges + w] = base;
        }
    }
    for _ in 0..blobs {
        let r0 = rng.gen_range(0..rings.max(1));
        let w0 = rng.gen_range(0..wedges.max(1));
        let dr = rng.gen_range(2..(rings / 3).max(3));
        let dw = rng.gen_range(3..(wedges / 6).max(4));
        let iv = rng.gen_range(0.0..255.0f32);
        let dv = rng.gen_range(4.0..30.0f32);
        for r in r0..(r0 + dr).min(rings) {
            for k in 0..dw {
                let p = r * wedges + (w0 + k) % wedges;
                i[p] = iv;
                d[p] = dv;
            }
        }
    }
    for p in 0..n {
        i[p] = (i[p] + rng.gen_range(-4.0..4.0f32)).clamp(0.0, 255.0);
        d[p] = if rng.gen_bool(0.15) {
            f32::NAN
        } else {
            d[p] + rng.gen_range(-0.2..0.2f32)
        };
    }
    (i, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_edges_and_wrap() {
        let (r, w) = (3, 5);
        let n = r * w;
        let i = vec![0.0f32; n];
        let d = vec![1.0f32; n];
        let g = AffinityGraph::build(r, w, &i, &d, &AffinityParams::default()).unwrap();
        // 3 rings × 5 wedge edges + 2 × 5 ring edges.
        assert_eq!(g.graph.edges().len(), 15 + 10);
        // Wrap-around: wedge 4 and wedge 0 of ring 1 are neighbours.
        let p = g.node(1, 4);
        assert!(g
            .graph
            .neighbours(p)
            .iter()
            .any(|a| a.node as usize == g.node(1, 0)));
        // Inner ring node has 3 neighbours, middle ring 4.
        assert_eq!(g.graph.neighbours(g.node(0, 2)).len(), 3);
        assert_eq!(g.graph.neighbours(g.node(1, 2)).len(), 4);
        // No ring wrap: ring 0 and ring 2 are not neighbours.
        assert!(!g
            .graph
            .neighbours(g.node(0, 0))
            .iter()
            .any(|a| a.node as usize == g.node(2, 0)));
        for e in g.graph.edges() {
            assert!((e.w - 1.0).abs() < 1e-12);
        }
        assert_eq!(g.ring_wedge(g.node(2, 3)), (2, 3));
    }

    #[test]
    fn two_and_one_wedges() {
        let p = AffinityParams::default();
        let g = AffinityGraph::build(2, 2, &[0.0; 4], &[0.0; 4], &p).unwrap();
        assert_eq!(g.graph.edges().len(), 2 + 2);
        let g = AffinityGraph::build(3, 1, &[0.0; 3], &[0.0; 3], &p).unwrap();
        assert_eq!(g.graph.edges().len(), 2);
    }

    #[test]
    fn capacity_formula_and_missing_disparity() {
        let p = AffinityParams {
            sigma_i: 10.0,
            sigma_d: 2.0,
            missing_disparity: 0.25,
        };
        let w = p.affinity(100.0, 110.0, 5.0, 7.0);
        assert!((w - (-1.0f64).exp() * (-1.0f64).exp()).abs() < 1e-12);
        let w = p.affinity(100.0, 105.0, f32::NAN, 7.0);
        assert!((w - (-0.25f64).exp() * 0.25).abs() < 1e-12);
        // Similar sectors have higher affinity than dissimilar ones.
        assert!(p.affinity(0.0, 1.0, 3.0, 3.0) > p.affinity(0.0, 30.0, 3.0, 3.0));
        assert!(p.affinity(0.0, 0.0, 3.0, 3.5) > p.affinity(0.0, 0.0, 3.0, 9.0));
    }

    #[test]
    fn bad_input_is_an_error() {
        let p = AffinityParams::default();
        assert!(matches!(
            AffinityGraph::build(0, 4, &[], &[], &p),
            Err(GraphError::Empty { .. })
        ));
        assert!(matches!(
            AffinityGraph::build(2, 2, &[0.0; 3], &[0.0; 4], &p),
            Err(GraphError::LengthMismatch {
                field: "intensity",
                ..
            })
        ));
        assert!(matches!(
            AffinityGraph::build(2, 2, &[0.0, f32::NAN, 0.0, 0.0], &[0.0; 4], &p),
            Err(GraphError::NonFinite {
                field: "intensity",
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            AffinityGraph::build(2, 2, &[0.0; 4], &[0.0, 0.0, f32::INFINITY, 0.0], &p),
            Err(GraphError::NonFinite {
                field: "disparity",
                index: 2,
                ..
            })
        ));
        let bad = AffinityParams { sigma_i: 0.0, ..p };
        assert!(matches!(
            AffinityGraph::build(2, 2, &[0.0; 4], &[0.0; 4], &bad),
            Err(GraphError::InvalidParameter {
                field: "sigma_i",
                ..
            })
        ));
        assert!(matches!(
            WeightedGraph::from_triples(3, &[(0, 1, 1.0), (1, 2, -1.0)]),
            Err(GraphError::InvalidCapacity { edge: 1, .. })
        ));
        assert!(matches!(
            WeightedGraph::from_triples(3, &[(0, 1, f64::NAN)]),
            Err(GraphError::InvalidCapacity { edge: 0, .. })
        ));
        assert!(matches!(
            WeightedGraph::from_triples(3, &[(0, 3, 1.0)]),
            Err(GraphError::NodeOutOfRange { node: 3, .. })
        ));
        assert!(matches!(
            WeightedGraph::from_triples(3, &[(1, 1, 1.0)]),
            Err(GraphError::SelfLoop { node: 1, .. })
        ));
        assert!(matches!(
            WeightedGraph::new(0, vec![]),
            Err(GraphError::Empty { .. })
        ));
        // The message names the edge.
        let msg = WeightedGraph::from_triples(3, &[(0, 1, 1.0), (1, 2, -1.0)])
            .unwrap_err()
            .to_string();
        assert!(msg.contains("edge 1") && msg.contains("-1"), "{msg}");
    }

    #[test]
    fn all_nan_disparity_is_accepted() {
        let p = AffinityParams::default();
        let g = AffinityGraph::build(2, 3, &[0.0; 6], &[f32::NAN; 6], &p).unwrap();
        for e in g.graph.edges() {
            assert!((e.w - p.missing_disparity).abs() < 1e-12);
        }
    }
}
