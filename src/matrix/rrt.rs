//! RRT-Connect (Kuffner & LaValle 2000) in the horizontal plane.
//!
//! Two trees grow from start and goal; each iteration extends one tree one step toward a
//! uniform sample, then greedily connects the other tree to the new node; the trees swap
//! roles every iteration. Seeded (`rand_pcg::Pcg64`), so plans are reproducible. The raw
//! path is shortcut-smoothed by the caller ([`super::app::shortcut`]).

use super::app::{PathPlanner, PlanProblem};
use super::MatrixError;
use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// The RRT-Connect planner (two trees grown towards each other), shortcut-smoothed by APP.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RrtConnect {
    /// Extension step (m).
    pub step: f64,
    /// Extension attempts before `NoPath`.
    pub max_iterations: usize,
}

impl Default for RrtConnect {
    fn default() -> Self {
        Self {
            step: 6.0,
            max_iterations: 6000,
        }
    }
}

struct Tree {
    pts: Vec<DVec2>,
    parent: Vec<usize>,
}

impl Tree {
    fn new(root: DVec2) -> Self {
        Self {
            pts: vec![root],
            parent: vec![usize::MAX],
        }
    }
    fn nearest(&self, q: DVec2) -> usize {
        let mut best = 0;
        let mut bd = f64::INFINITY;
        for (i, p) in self.pts.iter().enumerate() {
            let d = p.distance_squared(q);
            if d < bd {
                bd = d;
                best = i;
            }
        }
        best
    }
    fn push(&mut self, p: DVec2, parent: usize) -> usize {
        self.pts.push(p);
        self.parent.push(parent);
        self.pts.len() - 1
    }
    fn branch(&self, mut i: usize) -> Vec<DVec2> {
        let mut out = vec![];
        while i != usize::MAX {
            out.push(self.pts[i]);
            i = self.parent[i];
        }
        out
    }
}

enum Ext {
    Trapped,
    Advanced(usize),
    Reached(usize),
}

impl RrtConnect {
    fn extend(&self, t: &mut Tree, q: DVec2, prob: &PlanProblem) -> Ext {
        let n = t.nearest(q);
        let p = t.pts[n];
        let d = p.distance(q);
        let (new, reached) = if d <= self.step {
            (q, true)
        } else {
            (p + (q - p) * (self.step / d), false)
        };
        if !prob.world.segment_free(p, new) {
            return Ext::Trapped;
        }
        let i = t.push(new, n);
        if reached {
            Ext::Reached(i)
        } else {
            Ext::Advanced(i)
        }
    }

    fn connect(&self, t: &mut Tree, q: DVec2, prob: &PlanProblem) -> Ext {
        loop {
            match self.extend(t, q, prob) {
                Ext::Advanced(_) => continue,
                other => return other,
            }
        }
    }
}

impl PathPlanner for RrtConnect {
    fn name(&self) -> &'static str {
        "rrt-connect"
    }

    fn plan(&self, prob: &PlanProblem) -> Result<Vec<DVec2>, MatrixError> {
        let w = prob.world;
        let fail = |reason: String| MatrixError::NoPath {
            planner: "rrt-connect",
            reason,
        };
        if !(self.step.is_finite() && self.step > 0.0) {
            return Err(fail(format!("step {} must be > 0", self.step)));
        }
        if let Some(direct) = prob.endpoints_or_direct("rrt-connect")? {
            return Ok(direct);
        }
        let mut rng = Pcg64::seed_from_u64(prob.seed);
        let mut a = Tree::new(prob.start);
        let mut b = Tree::new(prob.goal);
        let mut a_is_start = true;
        let (lo, hi) = (w.bounds.min, w.bounds.max);
        for _ in 0..self.max_iterations {
            let q = DVec2::new(rng.gen_range(lo.x..hi.x), rng.gen_range(lo.y..hi.y));
            if let Ext::Advanced(i) | Ext::Reached(i) = self.extend(&mut a, q, prob) {
                let qn = a.pts[i];
                if let Ext::Reached(j) = self.connect(&mut b, qn, prob) {
                    let mut pa = a.branch(i);
                    let pb = b.branch(j);
                    pa.reverse(); // root(a) .. qn
                    let mut path = pa;
                    path.extend(pb.into_iter().skip(1)); // qn .. root(b)
                    if !a_is_start {
                        path.reverse();
                    }
                    return Ok(path);
                }
            }
            std::mem::swap(&mut a, &mut b);
            a_is_start = !a_is_start;
        }
        Err(fail(format!(
            "no connection after {} iterations",
            self.max_iterations
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::super::app::{CollisionWorld, Workspace};
    use super::super::Ellipse2;
    use super::*;
    use glam::dvec2;

    #[test]
    fn finds_a_free_path_through_a_gap() {
        // a wall with one gap at y ∈ (−5, 5)
        let world = CollisionWorld {
            ellipses: vec![
                Ellipse2::new(0, dvec2(0.0, 30.0), 3.0, 25.0, 0.0),
                Ellipse2::new(1, dvec2(0.0, -30.0), 3.0, 25.0, 0.0),
            ],
            bounds: Workspace {
                min: dvec2(-50.0, -50.0),
                max: dvec2(50.0, 50.0),
            },
        };
        let prob = PlanProblem {
            start: dvec2(-40.0, 40.0),
            goal: dvec2(40.0, -40.0),
            world: &world,
            seed: 3,
        };
        let path = RrtConnect::default().plan(&prob).unwrap();
        assert_eq!(path[0], prob.start);
        assert_eq!(*path.last().unwrap(), prob.goal);
        for w in path.windows(2) {
            assert!(world.segment_free(w[0], w[1]));
        }
        // deterministic
        assert_eq!(path, RrtConnect::default().plan(&prob).unwrap());
    }
}
