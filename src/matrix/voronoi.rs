//! Voronoi roadmap planner (Voronoi diagram / Delaunay triangulation, paper's APP (i)).
//!
//! Sites are points sampled on every obstacle boundary and on the workspace boundary. The
//! Delaunay triangulation of the sites (`spade`: robust predicates, O(n log n)) gives the
//! Voronoi diagram as its
//! dual: Voronoi vertices are triangle circumcentres, Voronoi edges join the circumcentres
//! of triangles that share an edge. Edges whose two sites belong to the same object are
//! dropped (they approximate the object's medial axis, not the space between objects),
//! the rest are kept when both ends and the segment are free: that approximates the
//! generalised Voronoi diagram, the maximum-clearance roadmap. Start and goal connect to
//! their nearest visible roadmap vertices; Dijkstra (`pathfinding`) finds the shortest
//! roadmap route.

use super::app::{PathPlanner, PlanProblem};
use super::MatrixError;
use glam::DVec2;
use ordered_float::OrderedFloat;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};
use std::cmp::Ordering;
use std::collections::HashMap;

/// The Voronoi roadmap planner: the Voronoi edges of a Delaunay triangulation of the obstacles'
/// boundary samples, searched with Dijkstra.
#[derive(Clone, Copy, Debug)]
pub(crate) struct VoronoiPlanner {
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

/// A Delaunay triangle: vertex indices and circumcentre.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Triangle {
    /// Indices of the three sites.
    pub v: [usize; 3],
    /// Circumcentre (x, y) in m: a Voronoi vertex.
    pub cc: DVec2,
}

/// A triangulation site: its position and its index in the caller's list.
#[derive(Clone, Copy, Debug)]
struct Site {
    p: Point2<f64>,
    i: usize,
}

impl HasPosition for Site {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.p
    }
}

/// Delaunay triangulation of `pts` (`spade`); triangles over indices into `pts`, each
/// with its circumcircle. Empty for fewer than 3 points, all-collinear points, or a
/// non-finite coordinate. Of coincident points one is kept.
pub(crate) fn delaunay(pts: &[DVec2]) -> Vec<Triangle> {
    let sites: Vec<Site> = pts
        .iter()
        .enumerate()
        .map(|(i, p)| Site {
            p: Point2::new(p.x, p.y),
            i,
        })
        .collect();
    let Ok(t) = DelaunayTriangulation::<Site>::bulk_load(sites) else {
        return vec![];
    };
    t.inner_faces()
        .map(|f| {
            let (cc, _) = f.circumcircle();
            Triangle {
                v: f.vertices().map(|v| v.data().i),
                cc: DVec2::new(cc.x, cc.y),
            }
        })
        .collect()
}

/// The roadmap: vertices and weighted undirected edges.
#[derive(Clone, Debug, Default)]
pub(crate) struct Roadmap {
    /// Roadmap vertices (x, y) in m.
    pub vertices: Vec<DVec2>,
    /// Per vertex: (neighbour, edge length in m).
    pub adj: Vec<Vec<(usize, f64)>>,
}

impl Roadmap {
    fn add_vertex(&mut self, p: DVec2) -> usize {
        self.vertices.push(p);
        self.adj.push(vec![]);
        self.vertices.len() - 1
    }
    fn add_edge(&mut self, a: usize, b: usize) {
        let w = self.vertices[a].distance(self.vertices[b]);
        self.adj[a].push((b, w));
        self.adj[b].push((a, w));
    }
    /// Shortest route `s` → `g` over the roadmap (`pathfinding`'s Dijkstra).
    fn dijkstra(&self, s: usize, g: usize) -> Option<Vec<usize>> {
        let next = |&u: &usize| {
            self.adj[u]
                .iter()
                .map(|&(v, w)| (v, OrderedFloat(w)))
                .collect::<Vec<_>>()
        };
        pathfinding::directed::dijkstra::dijkstra(&s, next, |&u| u == g).map(|(route, _)| route)
    }
}

impl VoronoiPlanner {
    /// Builds the roadmap for `prob.world` (exposed for plots and tests).
    pub(crate) fn roadmap(&self, prob: &PlanProblem) -> Roadmap {
        let w = prob.world;
        let mut rng = Pcg64::seed_from_u64(prob.seed ^ 0x5EED_F00D);
        let jitter = 1e-6 * (w.bounds.max.x - w.bounds.min.x).abs().max(1.0);
        let mut sites: Vec<DVec2> = Vec::new();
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
        let nx = (((hi.x - lo.x) / bs).ceil() as usize).max(2);
        let ny = (((hi.y - lo.y) / bs).ceil() as usize).max(2);
        for i in 0..nx {
            let x = lo.x + (hi.x - lo.x) * i as f64 / nx as f64;
            let x2 = hi.x - (hi.x - lo.x) * i as f64 / nx as f64;
            sites.push(DVec2::new(x, lo.y));
            sites.push(DVec2::new(x2, hi.y));
            owner.extend([usize::MAX, usize::MAX]);
        }
        for j in 0..ny {
            let y = lo.y + (hi.y - lo.y) * j as f64 / ny as f64;
            let y2 = hi.y - (hi.y - lo.y) * j as f64 / ny as f64;
            sites.push(DVec2::new(hi.x, y));
            sites.push(DVec2::new(lo.x, y2));
            owner.extend([usize::MAX, usize::MAX]);
        }
        for s in sites.iter_mut() {
            s.x += rng.gen_range(-jitter..jitter);
            s.y += rng.gen_range(-jitter..jitter);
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

    fn plan(&self, prob: &PlanProblem) -> Result<Vec<DVec2>, MatrixError> {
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
                rm.vertices[i]
                    .distance(p)
                    .partial_cmp(&rm.vertices[j].distance(p))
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
                return Err(fail(format!("{:?} sees no roadmap vertex", p.to_array())));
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
    use glam::dvec2;

    #[test]
    fn delaunay_is_empty_circle() {
        let mut rng = Pcg64::seed_from_u64(1);
        let pts: Vec<DVec2> = (0..150)
            .map(|_| dvec2(rng.gen_range(0.0..100.0), rng.gen_range(0.0..100.0)))
            .collect();
        let tris = delaunay(&pts);
        // Euler: a triangulation of n points with h hull points has 2n − 2 − h triangles
        assert!(tris.len() > 2 * pts.len() - 2 - 40 && tris.len() <= 2 * pts.len() - 5);
        for t in &tris {
            // `cc` is the circumcentre: the three vertices are equidistant from it
            let r2 = pts[t.v[0]].distance_squared(t.cc);
            for &v in &t.v[1..] {
                let d2 = pts[v].distance_squared(t.cc);
                assert!(
                    (d2 - r2).abs() <= 1e-9 * r2.max(1.0),
                    "{t:?}: not the circumcentre"
                );
            }
            for (i, p) in pts.iter().enumerate() {
                if t.v.contains(&i) {
                    continue;
                }
                let d2 = p.distance_squared(t.cc);
                assert!(d2 >= r2 * (1.0 - 1e-9), "point {i} inside circumcircle");
            }
        }
    }

    #[test]
    fn roadmap_path_keeps_clearance() {
        let world = CollisionWorld {
            ellipses: vec![
                Ellipse2::new(0, dvec2(0.0, 0.0), 10.0, 10.0, 0.0),
                Ellipse2::new(1, dvec2(25.0, 15.0), 6.0, 12.0, 0.3),
            ],
            bounds: Workspace {
                min: dvec2(-50.0, -50.0),
                max: dvec2(50.0, 50.0),
            },
        };
        let prob = PlanProblem {
            start: dvec2(-40.0, 0.0),
            goal: dvec2(45.0, 10.0),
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
