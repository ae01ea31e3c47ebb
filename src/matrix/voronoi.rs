//! Voronoi roadmap planner (Voronoi diagram / Delaunay triangulation, paper's APP (i)).
//!
//! Sites are points sampled on every obstacle boundary and on the workspace boundary. The
//! Delaunay triangulation of the sites (Bowyer–Watson) gives the Voronoi diagram as its
//! dual: Voronoi vertices are triangle circumcentres, Voronoi edges join the circumcentres
//! of triangles that share an edge. Edges whose two sites belong to the same object are
//! dropped (they approximate the object's medial axis, not the space between objects),
//! the rest are kept when both ends and the segment are free: that approximates the
//! generalised Voronoi diagram, the maximum-clearance roadmap. Start and goal connect to
//! their nearest visible roadmap vertices; Dijkstra finds the shortest roadmap route.

use super::app::{PathPlanner, PlanProblem};
use super::v2;
use super::MatrixError;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

#[derive(Clone, Copy, Debug)]
pub struct VoronoiPlanner {
    /// Spacing of the boundary samples (m).
    pub spacing: f64,
    /// Start/goal connect to up to this many visible roadmap vertices.
    pub connect_k: usize,
}

impl Default for VoronoiPlanner {
    fn default() -> Self {
        Self {
            spacing: 4.0,
            connect_k: 6,
        }
    }
}

/// A Delaunay triangle: vertex indices and circumcircle.
#[derive(Clone, Copy, Debug)]
pub struct Triangle {
    pub v: [usize; 3],
    pub cc: [f64; 2],
    pub r2: f64,
}

fn circum(p: [[f64; 2]; 3]) -> Option<([f64; 2], f64)> {
    let [a, b, c] = p;
    let d = 2.0 * (a[0] * (b[1] - c[1]) + b[0] * (c[1] - a[1]) + c[0] * (a[1] - b[1]));
    if d.abs() < 1e-300 {
        return None;
    }
    let a2 = a[0] * a[0] + a[1] * a[1];
    let b2 = b[0] * b[0] + b[1] * b[1];
    let c2 = c[0] * c[0] + c[1] * c[1];
    let ux = (a2 * (b[1] - c[1]) + b2 * (c[1] - a[1]) + c2 * (a[1] - b[1])) / d;
    let uy = (a2 * (c[0] - b[0]) + b2 * (a[0] - c[0]) + c2 * (b[0] - a[0])) / d;
    let r2 = (a[0] - ux).powi(2) + (a[1] - uy).powi(2);
    Some(([ux, uy], r2))
}

/// Bowyer–Watson Delaunay triangulation of `pts` (no three collinear after jitter).
/// Returns triangles over indices into `pts`.
pub fn delaunay(pts: &[[f64; 2]]) -> Vec<Triangle> {
    if pts.len() < 3 {
        return vec![];
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in pts {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1.0);
    let mid = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let n = pts.len();
    let mut all: Vec<[f64; 2]> = pts.to_vec();
    all.push([mid[0] - 20.0 * span, mid[1] - span]);
    all.push([mid[0], mid[1] + 20.0 * span]);
    all.push([mid[0] + 20.0 * span, mid[1] - span]);
    let mk = |v: [usize; 3], all: &[[f64; 2]]| {
        circum([all[v[0]], all[v[1]], all[v[2]]]).map(|(cc, r2)| Triangle { v, cc, r2 })
    };
    let mut tris = vec![mk([n, n + 1, n + 2], &all).expect("super triangle")];
    let mut edges: HashMap<(usize, usize), u32> = HashMap::new();
    for i in 0..n {
        let p = all[i];
        let mut bad = Vec::new();
        tris.retain(|t| {
            let d2 = (p[0] - t.cc[0]).powi(2) + (p[1] - t.cc[1]).powi(2);
            if d2 < t.r2 {
                bad.push(*t);
                false
            } else {
                true
            }
        });
        edges.clear();
        for t in &bad {
            for k in 0..3 {
                let (a, b) = (t.v[k], t.v[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        for t in &bad {
            for k in 0..3 {
                let (a, b) = (t.v[k], t.v[(k + 1) % 3]);
                if edges[&(a.min(b), a.max(b))] == 1 {
                    if let Some(nt) = mk([a, b, i], &all) {
                        tris.push(nt);
                    }
                }
            }
        }
    }
    tris.retain(|t| t.v.iter().all(|&v| v < n));
    tris
}

#[derive(PartialEq)]
struct Node(f64, usize);
impl Eq for Node {}
impl PartialOrd for Node {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Node {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.partial_cmp(&self.0).unwrap_or(Ordering::Equal)
    }
}

/// The roadmap: vertices and weighted undirected edges.
#[derive(Clone, Debug, Default)]
pub struct Roadmap {
    pub vertices: Vec<[f64; 2]>,
    pub adj: Vec<Vec<(usize, f64)>>,
}

impl Roadmap {
    fn add_vertex(&mut self, p: [f64; 2]) -> usize {
        self.vertices.push(p);
        self.adj.push(vec![]);
        self.vertices.len() - 1
    }
    fn add_edge(&mut self, a: usize, b: usize) {
        let w = v2::dist(self.vertices[a], self.vertices[b]);
        self.adj[a].push((b, w));
        self.adj[b].push((a, w));
    }
    fn dijkstra(&self, s: usize, g: usize) -> Option<Vec<usize>> {
        let n = self.vertices.len();
        let mut dist = vec![f64::INFINITY; n];
        let mut prev = vec![usize::MAX; n];
        let mut heap = BinaryHeap::new();
        dist[s] = 0.0;
        heap.push(Node(0.0, s));
        while let Some(Node(d, u)) = heap.pop() {
            if u == g {
                break;
            }
            if d > dist[u] {
                continue;
            }
            for &(v, w) in &self.adj[u] {
                let nd = d + w;
                if nd < dist[v] {
                    dist[v] = nd;
                    prev[v] = u;
                    heap.push(Node(nd, v));
                }
            }
        }
        if !dist[g].is_finite() {
            return None;
        }
        let mut out = vec![g];
        let mut u = g;
        while u != s {
            u = prev[u];
            out.push(u);
        }
        out.reverse();
        Some(out)
    }
}

impl VoronoiPlanner {
    /// Builds the roadmap for `prob.world` (exposed for plots and tests).
    pub fn roadmap(&self, prob: &PlanProblem) -> Roadmap {
        let w = prob.world;
        let mut rng = Pcg64::seed_from_u64(prob.seed ^ 0x5EED_F00D);
        let jitter = 1e-6 * (w.bounds.max[0] - w.bounds.min[0]).abs().max(1.0);
        let mut sites: Vec<[f64; 2]> = Vec::new();
        let mut owner: Vec<usize> = Vec::new(); // object index; usize::MAX = workspace boundary
        for (k, e) in w.ellipses.iter().enumerate() {
            let per = std::f64::consts::TAU * ((e.a * e.a + e.b * e.b) / 2.0).sqrt();
            let n = ((per / self.spacing).ceil() as usize).clamp(8, 400);
            for p in e.boundary(n) {
                if w.bounds.contains(p) {
                    sites.push(p);
                    owner.push(k);
                }
            }
        }
        let (lo, hi) = (w.bounds.min, w.bounds.max);
        let bs = 2.5 * self.spacing;
        let nx = (((hi[0] - lo[0]) / bs).ceil() as usize).max(2);
        let ny = (((hi[1] - lo[1]) / bs).ceil() as usize).max(2);
        for i in 0..nx {
            let x = lo[0] + (hi[0] - lo[0]) * i as f64 / nx as f64;
            let x2 = hi[0] - (hi[0] - lo[0]) * i as f64 / nx as f64;
            sites.push([x, lo[1]]);
            sites.push([x2, hi[1]]);
            owner.extend([usize::MAX, usize::MAX]);
        }
        for j in 0..ny {
            let y = lo[1] + (hi[1] - lo[1]) * j as f64 / ny as f64;
            let y2 = hi[1] - (hi[1] - lo[1]) * j as f64 / ny as f64;
            sites.push([hi[0], y]);
            sites.push([lo[0], y2]);
            owner.extend([usize::MAX, usize::MAX]);
        }
        for s in sites.iter_mut() {
            s[0] += rng.gen_range(-jitter..jitter);
            s[1] += rng.gen_range(-jitter..jitter);
        }
        let tris = delaunay(&sites);
        let mut rm = Roadmap::default();
        let mut tri_vertex = vec![usize::MAX; tris.len()];
        for (ti, t) in tris.iter().enumerate() {
            if w.point_free(t.cc) {
                tri_vertex[ti] = rm.add_vertex(t.cc);
            }
        }
        let mut by_edge: HashMap<(usize, usize), usize> = HashMap::new();
        for (ti, t) in tris.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (t.v[k], t.v[(k + 1) % 3]);
                let key = (a.min(b), a.max(b));
                if let Some(&tj) = by_edge.get(&key) {
                    let (va, vb) = (tri_vertex[ti], tri_vertex[tj]);
                    let same = owner[a] == owner[b];
                    if va != usize::MAX
                        && vb != usize::MAX
                        && !same
                        && w.segment_free(rm.vertices[va], rm.vertices[vb])
                    {
                        rm.add_edge(va, vb);
                    }
                } else {
                    by_edge.insert(key, ti);
                }
            }
        }
        rm
    }
}

impl PathPlanner for VoronoiPlanner {
    fn name(&self) -> &'static str {
        "voronoi"
    }

    fn plan(&self, prob: &PlanProblem) -> Result<Vec<[f64; 2]>, MatrixError> {
        let w = prob.world;
        let fail = |reason: String| MatrixError::NoPath {
            planner: "voronoi",
            reason,
        };
        if !(self.spacing.is_finite() && self.spacing > 0.0) {
            return Err(fail(format!("spacing {} must be > 0", self.spacing)));
        }
        if let Some(direct) = prob.endpoints_or_direct("voronoi")? {
            return Ok(direct);
        }
        let mut rm = self.roadmap(prob);
        let nv = rm.vertices.len();
        let s = rm.add_vertex(prob.start);
        let g = rm.add_vertex(prob.goal);
        for &q in &[s, g] {
            let p = rm.vertices[q];
            let mut order: Vec<usize> = (0..nv).collect();
            order.sort_by(|&i, &j| {
                v2::dist(rm.vertices[i], p)
                    .partial_cmp(&v2::dist(rm.vertices[j], p))
                    .unwrap_or(Ordering::Equal)
            });
            let mut linked = 0;
            for i in order.into_iter().take(60) {
                if w.segment_free(p, rm.vertices[i]) {
                    rm.add_edge(q, i);
                    linked += 1;
                    if linked >= self.connect_k {
                        break;
                    }
                }
            }
            if linked == 0 {
                return Err(fail(format!("{:?} sees no roadmap vertex", p)));
            }
        }
        let route = rm
            .dijkstra(s, g)
            .ok_or_else(|| fail("start and goal are in different roadmap components".into()))?;
        Ok(route.into_iter().map(|i| rm.vertices[i]).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::super::app::{CollisionWorld, Workspace};
    use super::super::Ellipse2;
    use super::*;

    #[test]
    fn delaunay_is_empty_circle() {
        let mut rng = Pcg64::seed_from_u64(1);
        let pts: Vec<[f64; 2]> = (0..150)
            .map(|_| [rng.gen_range(0.0..100.0), rng.gen_range(0.0..100.0)])
            .collect();
        let tris = delaunay(&pts);
        // Euler: a triangulation of n points with h hull points has 2n − 2 − h triangles
        assert!(tris.len() > 2 * pts.len() - 2 - 40 && tris.len() <= 2 * pts.len() - 5);
        for t in &tris {
            for (i, p) in pts.iter().enumerate() {
                if t.v.contains(&i) {
                    continue;
                }
                let d2 = (p[0] - t.cc[0]).powi(2) + (p[1] - t.cc[1]).powi(2);
                assert!(d2 >= t.r2 * (1.0 - 1e-9), "point {i} inside circumcircle");
            }
        }
    }

    #[test]
    fn roadmap_path_keeps_clearance() {
        let world = CollisionWorld {
            ellipses: vec![
                Ellipse2::new(0, [0.0, 0.0], 10.0, 10.0, 0.0),
                Ellipse2::new(1, [25.0, 15.0], 6.0, 12.0, 0.3),
            ],
            bounds: Workspace {
                min: [-50.0, -50.0],
                max: [50.0, 50.0],
            },
        };
        let prob = PlanProblem {
            start: [-40.0, 0.0],
            goal: [45.0, 10.0],
            world: &world,
            seed: 0,
        };
        let path = VoronoiPlanner::default().plan(&prob).unwrap();
        assert!(path.len() >= 3);
        for w in path.windows(2) {
            assert!(world.segment_free(w[0], w[1]));
        }
        // interior roadmap vertices stay clear of the obstacles (Voronoi: max clearance)
        for p in &path[1..path.len() - 1] {
            for e in &world.ellipses {
                assert!(e.rho(*p) > 1.05, "{p:?} hugs obstacle {}", e.id);
            }
        }
    }
}
