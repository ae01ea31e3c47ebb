//! APP: autonomous path planning.
//!
//! [`plan_route`] turns a mission route (an ordered list of route points) into waypoints
//! that keep every obstacle's safety region clear: each leg that the straight segment
//! cannot fly is replaced by a detour from a [`PathPlanner`] (RRT-Connect or Voronoi),
//! shortcut-smoothed. Planning uses the safety regions grown by a further `buffer` so
//! that ATG has room to round the corners; the buffer is shrunk per obstacle where the
//! start or a route point lies in it, never below the safety margin itself.
//!
//! Each output [`Waypoint`] carries its safe-set boundary: the radius of a disc around it
//! that is free of every safety region (a lower bound on the distance to the nearest one).

use super::rrt::RrtConnect;
use super::voronoi::VoronoiPlanner;
use super::{xy, Ellipse2, MatrixError, ObstacleConstraint, SafetyRegion};
use glam::DVec2;

/// Axis-aligned planning bounds in the horizontal plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Workspace {
    /// Lower corner (x, y) in m.
    pub min: DVec2,
    /// Upper corner (x, y) in m; each coordinate above `min`'s.
    pub max: DVec2,
}

impl Workspace {
    /// Whether `p` lies in the bounds (edges included).
    pub fn contains(&self, p: DVec2) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }
}

/// Obstacles (horizontal ellipses) and bounds: the collision predicates planners use.
#[derive(Clone, Debug)]
pub struct CollisionWorld {
    /// The obstacles, as horizontal ellipses (m).
    pub ellipses: Vec<Ellipse2>,
    /// The planning bounds; points outside are not free.
    pub bounds: Workspace,
}

impl CollisionWorld {
    /// Whether `p` is inside the bounds and outside every ellipse.
    pub(crate) fn point_free(&self, p: DVec2) -> bool {
        self.bounds.contains(p) && self.ellipses.iter().all(|e| !e.contains(p))
    }
    /// Whether the segment `p`–`q` stays inside the bounds and misses every ellipse.
    pub(crate) fn segment_free(&self, p: DVec2, q: DVec2) -> bool {
        self.bounds.contains(p)
            && self.bounds.contains(q)
            && self.ellipses.iter().all(|e| !e.segment_hits(p, q))
    }
    /// First ellipse that contains `p`.
    pub fn inside(&self, p: DVec2) -> Option<&Ellipse2> {
        self.ellipses.iter().find(|e| e.contains(p))
    }
}

/// One planning query: a collision-free polyline from `start` to `goal`.
#[derive(Clone, Debug)]
pub struct PlanProblem<'a> {
    /// Start point (x, y) in m.
    pub start: DVec2,
    /// Goal point (x, y) in m.
    pub goal: DVec2,
    /// Obstacles and bounds the path must avoid.
    pub world: &'a CollisionWorld,
    /// Seed of the planner's random sampling (a fixed seed gives a fixed path).
    pub seed: u64,
}

impl PlanProblem<'_> {
    /// The checks every planner starts with: start and goal must be free (else
    /// `NoPath` from `planner`); when the straight segment is free it is the answer.
    pub(crate) fn endpoints_or_direct(
        &self,
        planner: &'static str,
    ) -> Result<Option<Vec<DVec2>>, MatrixError> {
        let fail = |reason: String| MatrixError::NoPath { planner, reason };
        if !self.world.point_free(self.start) {
            return Err(fail(format!(
                "start {:?} is not free",
                self.start.to_array()
            )));
        }
        if !self.world.point_free(self.goal) {
            return Err(fail(format!("goal {:?} is not free", self.goal.to_array())));
        }
        if self.world.segment_free(self.start, self.goal) {
            return Ok(Some(vec![self.start, self.goal]));
        }
        Ok(None)
    }
}

/// A 2-D path planner. Implementations return a polyline whose first point is `start`,
/// last point is `goal`, and whose segments are all free in `world`.
pub trait PathPlanner {
    /// Short name of the planner, as reported in [`Plan::planner`].
    fn name(&self) -> &'static str;
    /// Plans a free polyline for `problem`; `MatrixError::NoPath` when none is found.
    fn plan(&self, problem: &PlanProblem) -> Result<Vec<DVec2>, MatrixError>;
}

/// Which planner APP uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlannerKind {
    /// RRT-Connect (bidirectional rapidly exploring random trees).
    Rrt,
    /// Shortest path along the Voronoi diagram of the obstacles.
    Voronoi,
}

impl PlannerKind {
    /// The planner's name ("rrt-connect" or "voronoi").
    pub fn name(self) -> &'static str {
        match self {
            PlannerKind::Rrt => "rrt-connect",
            PlannerKind::Voronoi => "voronoi",
        }
    }
    /// A planner of this kind with its default settings.
    pub fn planner(self) -> Box<dyn PathPlanner> {
        match self {
            PlannerKind::Rrt => Box::new(RrtConnect::default()),
            PlannerKind::Voronoi => Box::new(VoronoiPlanner::default()),
        }
    }
}

impl std::str::FromStr for PlannerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "rrt" | "rrt-connect" => Ok(PlannerKind::Rrt),
            "voronoi" => Ok(PlannerKind::Voronoi),
            _ => Err(format!("unknown planner {s:?} (rrt | voronoi)")),
        }
    }
}

/// Greedy shortcut smoothing: from each kept point jump to the farthest later point that
/// is visible. Keeps the endpoints; the result's segments are free if the input's are.
pub fn shortcut(path: &[DVec2], world: &CollisionWorld) -> Vec<DVec2> {
    if path.len() <= 2 {
        return path.to_vec();
    }
    let mut out = vec![path[0]];
    let mut i = 0;
    while i < path.len() - 1 {
        let mut j = path.len() - 1;
        while j > i + 1 && !world.segment_free(path[i], path[j]) {
            j -= 1;
        }
        out.push(path[j]);
        i = j;
    }
    out
}

/// APP settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AppConfig {
    /// Safety margin around every obstacle (m).
    pub margin: f64,
    /// Extra inflation used while planning, room for ATG's corner rounding (m).
    pub buffer: f64,
    /// Centre uncertainty multiplier for the safety region.
    pub n_sigma: f64,
    /// The planner used for legs the straight segment cannot fly.
    pub planner: PlannerKind,
    /// Planning bounds.
    pub bounds: Workspace,
}

impl AppConfig {
    /// Checks that the margins are finite and ≥ 0 and the bounds are non-empty (`InvalidConfig`
    /// naming the field otherwise).
    pub fn validate(&self) -> Result<(), MatrixError> {
        let chk = |field: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(MatrixError::InvalidConfig {
                    field,
                    reason: format!("{v} must be finite and ≥ 0"),
                })
            }
        };
        chk("margin", self.margin)?;
        chk("buffer", self.buffer)?;
        chk("n_sigma", self.n_sigma)?;
        let b = self.bounds;
        if !(b.min.is_finite() && b.max.is_finite() && b.min.x < b.max.x && b.min.y < b.max.y) {
            return Err(MatrixError::InvalidConfig {
                field: "bounds",
                reason: format!("{b:?} is empty or not finite"),
            });
        }
        Ok(())
    }
}

/// A point of the mission route. `required` points must be reached (a goal); optional
/// ones (loiter circle vertices) are skipped when they fall inside a safety region.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoutePoint {
    /// Position (x, y, z) in m.
    pub p: [f64; 3],
    /// Whether the point must be reached (a goal) rather than skipped when blocked.
    pub required: bool,
    /// Index of the point in the mission route.
    pub index: usize,
}

/// A waypoint with its safe-set boundary (radius of a disc free of all safety regions).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Waypoint {
    /// Position (x, y, z) in m.
    pub p: [f64; 3],
    /// Radius (m) of a disc around the waypoint free of every safety region, at most
    /// `SAFE_RADIUS_CAP`.
    pub safe_radius: f64,
    /// Index of the route point this waypoint realises, if any.
    pub route_index: Option<usize>,
}

/// APP output.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The waypoints, from the start to the last kept route point.
    pub waypoints: Vec<Waypoint>,
    /// Name of the planner that produced the detours.
    pub planner: &'static str,
    /// Legs that needed a detour.
    pub detours: usize,
    /// Route points skipped because they lay inside a safety region.
    pub skipped: Vec<usize>,
}

/// Cap on the reported safe-set radius (m).
pub(crate) const SAFE_RADIUS_CAP: f64 = 200.0;

fn check_point(p: [f64; 3], index: usize, field: &'static str) -> Result<(), MatrixError> {
    if p.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(MatrixError::InvalidWaypoint {
            index,
            field,
            reason: format!("{p:?} is not finite"),
        })
    }
}

/// Plans waypoints from `start` (optionally through a lead-in point `lead`, which keeps
/// the current heading) along `route`, keeping out of every obstacle's safety region.
pub fn plan_route(
    start: [f64; 3],
    lead: Option<[f64; 3]>,
    route: &[RoutePoint],
    obstacles: &[ObstacleConstraint],
    cfg: &AppConfig,
    seed: u64,
) -> Result<Plan, MatrixError> {
    check_inputs(start, lead, route, obstacles, cfg)?;
    let safety = safety_in_band(start, lead, route, obstacles, cfg);
    let s2 = xy(start);
    if !cfg.bounds.contains(s2) {
        return Err(MatrixError::OutsideWorkspace { point: s2 });
    }
    if let Some(s) = safety.iter().find(|s| s.ellipse().contains(s2)) {
        return Err(MatrixError::StartInObstacle { id: s.id, start });
    }
    let (kept, skipped) = keep_reachable(route, &safety, cfg)?;
    if let Some(l) = lead {
        let l2 = xy(l);
        if !(cfg.bounds.contains(l2) && safety.iter().all(|s| !s.ellipse().segment_hits(s2, l2))) {
            return Err(MatrixError::Infeasible(format!(
                "lead-in to {:?} along the heading is blocked",
                l2.to_array()
            )));
        }
    }
    // the anchors the planning inflation must keep outside: start, lead-in, kept points
    let mut anchors: Vec<DVec2> = vec![s2];
    if let Some(l) = lead {
        anchors.push(xy(l));
    }
    anchors.extend(kept.iter().map(|r| xy(r.p)));
    let world = CollisionWorld {
        ellipses: planning_ellipses(&safety, &anchors, cfg.buffer),
        bounds: cfg.bounds,
    };
    // the lead-in must also be free in the planning world (buffer may have shrunk)
    if let Some(l) = lead {
        if !world.segment_free(s2, xy(l)) {
            return Err(MatrixError::Infeasible(format!(
                "lead-in to {:?} along the heading is blocked",
                xy(l).to_array()
            )));
        }
    }
    let planner = cfg.planner.planner();
    let mut pts: Vec<([f64; 3], Option<usize>)> = vec![(start, None)];
    if let Some(l) = lead {
        pts.push((l, None));
    }
    let detours = fly_legs(&mut pts, &kept, &world, planner.as_ref(), seed)?;
    let safety_world: Vec<Ellipse2> = safety.iter().map(|s| s.ellipse()).collect();
    let waypoints = pts
        .into_iter()
        .map(|(p, route_index)| {
            let q = xy(p);
            let r = safety_world
                .iter()
                .map(|e| e.clearance_lb(q))
                .fold(SAFE_RADIUS_CAP, f64::min);
            Waypoint {
                p,
                safe_radius: r,
                route_index,
            }
        })
        .collect();
    Ok(Plan {
        waypoints,
        planner: planner.name(),
        detours,
        skipped,
    })
}

/// `plan_route`'s input checks: the configuration, finite points, a non-empty route and
/// valid obstacles.
fn check_inputs(
    start: [f64; 3],
    lead: Option<[f64; 3]>,
    route: &[RoutePoint],
    obstacles: &[ObstacleConstraint],
    cfg: &AppConfig,
) -> Result<(), MatrixError> {
    cfg.validate()?;
    check_point(start, 0, "start")?;
    if let Some(l) = lead {
        check_point(l, 0, "lead")?;
    }
    for (i, r) in route.iter().enumerate() {
        check_point(r.p, i, "route")?;
    }
    if route.is_empty() {
        return Err(MatrixError::TooFewWaypoints(1));
    }
    for (i, o) in obstacles.iter().enumerate() {
        o.validate(i)?;
    }
    Ok(())
}

/// The safety regions of the obstacles that overlap the altitude band the start, the
/// lead-in and the route span.
fn safety_in_band(
    start: [f64; 3],
    lead: Option<[f64; 3]>,
    route: &[RoutePoint],
    obstacles: &[ObstacleConstraint],
    cfg: &AppConfig,
) -> Vec<SafetyRegion> {
    let zs = route
        .iter()
        .map(|r| r.p[2])
        .chain([start[2]])
        .chain(lead.map(|l| l[2]));
    let (z0, z1) = zs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), z| {
        (a.min(z), b.max(z))
    });
    obstacles
        .iter()
        .map(|o| o.safety_region(cfg.margin, cfg.n_sigma))
        .filter(|s| s.overlaps_band(z0, z1))
        .collect()
}

/// Splits the route into the points kept and the indices skipped: a required point
/// outside the workspace or inside a safety region is an error, an optional one is
/// skipped. An empty result is `Infeasible`.
fn keep_reachable(
    route: &[RoutePoint],
    safety: &[SafetyRegion],
    cfg: &AppConfig,
) -> Result<(Vec<RoutePoint>, Vec<usize>), MatrixError> {
    let mut kept: Vec<RoutePoint> = Vec::with_capacity(route.len());
    let mut skipped = Vec::new();
    for r in route {
        let p = xy(r.p);
        let inside = safety.iter().find(|s| s.ellipse().contains(p));
        if !cfg.bounds.contains(p) {
            if r.required {
                return Err(MatrixError::OutsideWorkspace { point: p });
            }
            skipped.push(r.index);
        } else if let Some(s) = inside {
            if r.required {
                return Err(MatrixError::GoalInObstacle {
                    id: s.id,
                    goal: r.p,
                });
            }
            skipped.push(r.index);
        } else {
            kept.push(*r);
        }
    }
    if kept.is_empty() {
        return Err(MatrixError::Infeasible(
            "every route point lies inside a safety region".into(),
        ));
    }
    Ok((kept, skipped))
}

/// Per-obstacle planning inflation: each safety region grown by `buffer`, shrunk where
/// needed to keep every anchor outside (never below the safety region itself).
fn planning_ellipses(safety: &[SafetyRegion], anchors: &[DVec2], buffer: f64) -> Vec<Ellipse2> {
    safety
        .iter()
        .map(|s| {
            let e = s.ellipse();
            let mut g = buffer;
            // largest g ≤ buffer with every anchor outside (bisection; ρ is monotone in g)
            let ok = |g: f64| {
                let eg = Ellipse2::new(e.id, e.c, e.a + g, e.b + g, e.yaw);
                anchors.iter().all(|p| eg.rho(*p) > 1.0 + 1e-9)
            };
            if !ok(g) {
                let (mut lo, mut hi) = (0.0, g);
                for _ in 0..30 {
                    let mid = 0.5 * (lo + hi);
                    if ok(mid) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                g = lo * 0.95;
            }
            Ellipse2::new(e.id, e.c, e.a + g, e.b + g, e.yaw)
        })
        .collect()
}

/// Appends the legs to every kept route point to `pts`: the straight segment where it is
/// free in `world`, else a shortcut-smoothed detour from `planner` (altitude interpolated
/// along it). Returns the number of detours.
fn fly_legs(
    pts: &mut Vec<([f64; 3], Option<usize>)>,
    kept: &[RoutePoint],
    world: &CollisionWorld,
    planner: &dyn PathPlanner,
    seed: u64,
) -> Result<usize, MatrixError> {
    let mut detours = 0;
    for (k, r) in kept.iter().enumerate() {
        let a3 = pts.last().unwrap().0;
        let (a, b) = (xy(a3), xy(r.p));
        if a.distance(b) < 1e-6 {
            // coincides with the previous point: keep one
            pts.last_mut().unwrap().1 = Some(r.index);
            continue;
        }
        if !world.segment_free(a, b) {
            let prob = PlanProblem {
                start: a,
                goal: b,
                world,
                seed: seed
                    .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    .wrapping_add(k as u64),
            };
            let raw = planner.plan(&prob)?;
            let det = shortcut(&raw, world);
            detours += 1;
            let total: f64 = det.windows(2).map(|w| w[0].distance(w[1])).sum();
            let mut acc = 0.0;
            for w in det.windows(2).take(det.len().saturating_sub(2)) {
                acc += w[0].distance(w[1]);
                let f = if total > 0.0 { acc / total } else { 1.0 };
                let q = w[1];
                pts.push(([q.x, q.y, a3[2] + (r.p[2] - a3[2]) * f], None));
            }
        }
        pts.push((r.p, Some(r.index)));
    }
    Ok(detours)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(kind: PlannerKind) -> AppConfig {
        AppConfig {
            margin: 2.0,
            buffer: 3.0,
            n_sigma: 3.0,
            planner: kind,
            bounds: Workspace {
                min: DVec2::splat(-100.0),
                max: DVec2::splat(100.0),
            },
        }
    }

    fn wall() -> Vec<ObstacleConstraint> {
        vec![
            ObstacleConstraint::new(1, [0.0, 0.0, 20.0], [8.0, 30.0, 40.0]),
            ObstacleConstraint::new(2, [30.0, 25.0, 20.0], [6.0, 6.0, 40.0]),
        ]
    }

    fn check_plan(plan: &Plan, obs: &[ObstacleConstraint], margin: f64) {
        for w in plan.waypoints.windows(2) {
            for o in obs {
                let e = o.safety_region(margin, 3.0).ellipse();
                assert!(
                    !e.segment_hits(xy(w[0].p), xy(w[1].p)),
                    "segment {w:?} hits {}",
                    o.id
                );
            }
        }
        for w in &plan.waypoints {
            assert!(w.safe_radius >= 0.0);
            for o in obs {
                let e = o.safety_region(margin, 3.0).ellipse();
                // safe disc really free (sampled)
                for q in Ellipse2::new(0, xy(w.p), w.safe_radius, w.safe_radius, 0.0).boundary(64) {
                    assert!(!e.contains(q));
                }
            }
        }
    }

    #[test]
    fn both_planners_detour_around_a_wall() {
        for kind in [PlannerKind::Rrt, PlannerKind::Voronoi] {
            let route = [RoutePoint {
                p: [60.0, 0.0, 30.0],
                required: true,
                index: 0,
            }];
            let plan =
                plan_route([-60.0, 0.0, 20.0], None, &route, &wall(), &cfg(kind), 7).unwrap();
            assert_eq!(plan.detours, 1, "{kind:?}");
            assert!(plan.waypoints.len() >= 3, "{kind:?}: {:?}", plan.waypoints);
            assert_eq!(plan.waypoints.last().unwrap().route_index, Some(0));
            check_plan(&plan, &wall(), 2.0);
            // altitude interpolated monotonically
            for w in plan.waypoints.windows(2) {
                assert!(w[1].p[2] >= w[0].p[2] - 1e-9);
            }
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let c = cfg(PlannerKind::Rrt);
        let goal = [RoutePoint {
            p: [60.0, 0.0, 30.0],
            required: true,
            index: 0,
        }];
        let e = plan_route([0.0, 0.0, 20.0], None, &goal, &wall(), &c, 1).unwrap_err();
        assert!(
            matches!(e, MatrixError::StartInObstacle { id: 1, .. }),
            "{e}"
        );
        let inside = [RoutePoint {
            p: [30.0, 25.0, 20.0],
            required: true,
            index: 0,
        }];
        let e = plan_route([-60.0, 0.0, 20.0], None, &inside, &wall(), &c, 1).unwrap_err();
        assert!(
            matches!(e, MatrixError::GoalInObstacle { id: 2, .. }),
            "{e}"
        );
        let nan = [RoutePoint {
            p: [f64::NAN, 0.0, 30.0],
            required: true,
            index: 0,
        }];
        let e = plan_route([-60.0, 0.0, 20.0], None, &nan, &wall(), &c, 1).unwrap_err();
        assert!(e.to_string().contains("route"), "{e}");
        // a goal enclosed by a ring of obstacles: unreachable
        let ring: Vec<_> = (0..16)
            .map(|k| {
                let a = k as f64 / 16.0 * std::f64::consts::TAU;
                ObstacleConstraint::new(
                    k,
                    [50.0 + 15.0 * a.cos(), 15.0 * a.sin(), 20.0],
                    [5.0, 5.0, 40.0],
                )
            })
            .collect();
        let g = [RoutePoint {
            p: [50.0, 0.0, 20.0],
            required: true,
            index: 0,
        }];
        for kind in [PlannerKind::Rrt, PlannerKind::Voronoi] {
            let e = plan_route([-60.0, 0.0, 20.0], None, &g, &ring, &cfg(kind), 1).unwrap_err();
            assert!(matches!(e, MatrixError::NoPath { .. }), "{kind:?}: {e}");
        }
        // optional points inside are skipped
        let r = [
            RoutePoint {
                p: [30.0, 25.0, 20.0],
                required: false,
                index: 0,
            },
            RoutePoint {
                p: [60.0, 60.0, 20.0],
                required: false,
                index: 1,
            },
        ];
        let plan = plan_route([-60.0, 60.0, 20.0], None, &r, &wall(), &c, 1).unwrap();
        assert_eq!(plan.skipped, vec![0]);
    }

    #[test]
    fn shortcut_keeps_free_segments() {
        let world = CollisionWorld {
            ellipses: vec![Ellipse2::new(0, DVec2::ZERO, 5.0, 5.0, 0.0)],
            bounds: cfg(PlannerKind::Rrt).bounds,
        };
        let path: Vec<DVec2> = (0..=20)
            .map(|k| {
                let a = std::f64::consts::PI * (1.0 - k as f64 / 20.0);
                DVec2::new(10.0 * a.cos(), 10.0 * a.sin())
            })
            .collect();
        let s = shortcut(&path, &world);
        assert!(s.len() < path.len() && s.len() >= 3);
        for w in s.windows(2) {
            assert!(world.segment_free(w[0], w[1]));
        }
    }
}
