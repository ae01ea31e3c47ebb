//! ADM: autonomous decision making.
//!
//! Rules, in order (evaluated every control step by `Adm::decide`):
//! 1. **Re-task** — the ADP limits dropped and the loiter circle can no longer be flown at
//!    the mission speed (its required radius, `required_radius`, exceeds the current one):
//!    move to the smallest larger circle that can (rounded up to `radius_step`). If that
//!    circle does not fit in `max_radius`, **abort**.
//! 2. **Re-plan** — the limits changed otherwise (the trajectory must be refitted), there is
//!    no trajectory yet, the vehicle is more than `max_off_track` from its trajectory, or a
//!    collision obstacle's safety region meets the remaining trajectory.
//! 3. Otherwise continue.
//!
//! Planning ([`Adm::plan`]) is conflict resolution: APP + ATG from the vehicle's current
//! pose through the remaining route, trying in turn the configured planner, a second seed,
//! the other planner and finally no planning buffer. If all fail the mission is
//! **aborted**: the documented abort manoeuvre is to brake to a hover along the current
//! trajectory (`super::atg::Trajectory::braking_from`); a start inside a safety region
//! aborts at once.

use super::adp::AdpLimits;
use super::app::{plan_route, AppConfig, Plan, PlannerKind, RoutePoint};
use super::atg::{corner_curvature_coeff, fit, AtgConfig, Trajectory, RESERVE};
use super::Pose;
use super::{wrap_angle, xy, MatrixError, ObstacleConstraint, SafetyRegion};
use glam::DVec2;
use std::f64::consts::{PI, TAU};

/// The mission ADM pursues.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mission {
    /// Fly to `goal` and hover there.
    GoTo {
        /// Goal position (x, y, z) in m.
        goal: [f64; 3],
    },
    /// Fly `laps` counter-clockwise laps of the circle at `speed` m/s.
    Loiter {
        /// Centre of the circle (m).
        centre: [f64; 3],
        /// Radius (m, > 0).
        radius: f64,
        /// Number of laps (> 0; fractional allowed).
        laps: f64,
        /// Speed along the circle (m/s).
        speed: f64,
    },
}

impl Mission {
    /// Checks the mission's numbers (`InvalidConfig` names the field, e.g. `mission.radius`).
    pub fn validate(&self) -> Result<(), MatrixError> {
        let bad =
            |field: &'static str, reason: String| Err(MatrixError::InvalidConfig { field, reason });
        match *self {
            Mission::GoTo { goal } => {
                if !goal.iter().all(|v| v.is_finite()) {
                    return bad("mission.goal", format!("{goal:?} is not finite"));
                }
            }
            Mission::Loiter {
                centre,
                radius,
                laps,
                speed,
            } => {
                if !centre.iter().all(|v| v.is_finite()) {
                    return bad("mission.centre", format!("{centre:?} is not finite"));
                }
                if !(radius.is_finite() && radius > 0.0) {
                    return bad("mission.radius", format!("{radius} must be > 0"));
                }
                if !(laps.is_finite() && laps > 0.0) {
                    return bad("mission.laps", format!("{laps} must be > 0"));
                }
                if !(speed.is_finite() && speed > 0.0) {
                    return bad("mission.speed", format!("{speed} must be > 0"));
                }
            }
        }
        Ok(())
    }
}

/// ADM settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdmConfig {
    /// Vertices of the polygon APP puts on a loiter circle.
    pub vertices: usize,
    /// Required radius is multiplied by this before rounding.
    pub retask_margin: f64,
    /// Re-tasked radii are rounded up to a multiple of this (m).
    pub radius_step: f64,
    /// Largest circle ADM may re-task to (m).
    pub max_radius: f64,
    /// Lead-in along the current heading, in seconds of flight at the current speed.
    pub lead_time: f64,
    /// Re-plan from the current pose when the vehicle is this far off its trajectory (m).
    pub max_off_track: f64,
}

impl Default for AdmConfig {
    fn default() -> Self {
        Self {
            vertices: 16,
            retask_margin: 1.1,
            radius_step: 5.0,
            max_radius: 140.0,
            lead_time: 2.0,
            max_off_track: 3.0,
        }
    }
}

/// Smallest radius of a loiter circle (polygon of `vertices` waypoints, corners rounded by
/// ATG) that can be flown at `speed` under `limits`.
pub(crate) fn required_radius(speed: f64, limits: &AdpLimits, vertices: usize) -> f64 {
    let n = vertices.max(3) as f64;
    let v = speed.min(limits.v_max);
    let k_allow = RESERVE * (limits.turn_rate_max / v).min(0.9 * 0.8 * limits.a_max / (v * v));
    let coeff = corner_curvature_coeff(TAU / n);
    // corners share each side: d ≤ R·sin(π/n)
    coeff / (k_allow * (PI / n).sin())
}

/// What ADM decided this step.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Decision {
    /// Keep flying the current trajectory.
    Continue,
    /// Plan a new trajectory (the reason).
    Replan(String),
    /// Re-task the loiter to a circle of `radius` (m) and plan again.
    Retask {
        /// The new loiter radius (m).
        radius: f64,
        /// Why the circle could not be held.
        reason: String,
    },
    /// Abort the mission and brake to hover (the reason).
    Abort(String),
}

/// The decision-making layer: mission, route and progress along it.
#[derive(Clone, Debug)]
pub struct Adm {
    /// The mission as currently tasked.
    pub mission: Mission,
    /// Decision settings.
    pub cfg: AdmConfig,
    route: Vec<RoutePoint>,
    next: usize,
}

/// Loiter route: polygon vertices from an entry angle, `laps` laps CCW.
fn loiter_route(
    centre: [f64; 3],
    radius: f64,
    laps: f64,
    n: usize,
    pose: &Pose,
) -> Vec<RoutePoint> {
    let c = xy(centre);
    let p = xy(pose.p);
    let rel = p - c;
    let dist = rel.length();
    let step = TAU / n as f64;
    let theta_entry = if dist > radius * 1.05 {
        // CCW tangent point from the outside
        let phi = rel.y.atan2(rel.x);
        let alpha = (radius / dist).acos();
        let cands = [phi + alpha, phi - alpha];
        let mut best = cands[0];
        let mut best_dot = f64::NEG_INFINITY;
        for th in cands {
            let tpt = DVec2::new(c.x + radius * th.cos(), c.y + radius * th.sin());
            let dir = DVec2::new(-(th.sin()), th.cos());
            let d = (tpt - p).dot(dir);
            if d > best_dot {
                best_dot = d;
                best = th;
            }
        }
        best + 0.5 * step
    } else {
        // inside (or on) the circle: the vertex needing the least turn from the heading
        let mut best = 0.0;
        let mut best_score = f64::INFINITY;
        let base = rel.y.atan2(rel.x);
        for k in 1..n {
            let th = base + k as f64 * step;
            let q = DVec2::new(c.x + radius * th.cos(), c.y + radius * th.sin());
            let d = q - p;
            if d.length() < 0.3 * radius {
                continue;
            }
            let turn = wrap_angle(d.y.atan2(d.x) - pose.heading).abs();
            if turn < best_score {
                best_score = turn;
                best = th;
            }
        }
        best
    };
    let count = (laps * n as f64).ceil() as usize;
    (0..=count)
        .map(|j| {
            let th = theta_entry + j as f64 * step;
            RoutePoint {
                p: [
                    c[0] + radius * th.cos(),
                    c[1] + radius * th.sin(),
                    centre[2],
                ],
                required: false,
                index: j,
            }
        })
        .collect()
}

impl Adm {
    /// ADM for `mission` from `pose` (the loiter entry point is chosen from it); validates both.
    pub fn new(mission: Mission, cfg: AdmConfig, pose: &Pose) -> Result<Self, MatrixError> {
        mission.validate()?;
        if cfg.vertices < 3 {
            return Err(MatrixError::InvalidConfig {
                field: "adm.vertices",
                reason: format!("{} < 3", cfg.vertices),
            });
        }
        for (f, v) in [
            ("adm.retask_margin", cfg.retask_margin),
            ("adm.radius_step", cfg.radius_step),
            ("adm.max_radius", cfg.max_radius),
            ("adm.lead_time", cfg.lead_time),
            ("adm.max_off_track", cfg.max_off_track),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(MatrixError::InvalidConfig {
                    field: f,
                    reason: format!("{v} must be > 0"),
                });
            }
        }
        let mut adm = Self {
            mission,
            cfg,
            route: vec![],
            next: 0,
        };
        adm.build_route(pose);
        Ok(adm)
    }

    fn build_route(&mut self, pose: &Pose) {
        self.route = match self.mission {
            Mission::GoTo { goal } => vec![RoutePoint {
                p: goal,
                required: true,
                index: 0,
            }],
            Mission::Loiter {
                centre,
                radius,
                laps,
                ..
            } => loiter_route(centre, radius, laps, self.cfg.vertices, pose),
        };
        self.next = 0;
    }

    /// Route points not yet passed.
    pub fn remaining(&self) -> &[RoutePoint] {
        &self.route[self.next.min(self.route.len())..]
    }

    /// The whole route, passed points included.
    pub fn route(&self) -> &[RoutePoint] {
        &self.route
    }

    /// Marks route points the vehicle has passed on `traj` at time `t` (relative).
    pub(crate) fn update_progress(&mut self, traj: &Trajectory, t: f64) {
        let s = traj.sample(t).s;
        for (w, &ws) in traj.waypoints.iter().zip(traj.waypoint_s()) {
            if let Some(j) = w.route_index {
                if ws <= s + 1e-6 && j + 1 > self.next {
                    self.next = j + 1;
                }
            }
        }
    }

    /// All route points passed.
    pub(crate) fn route_done(&self) -> bool {
        self.next >= self.route.len()
    }

    /// The rules (see the module docs).
    pub(crate) fn decide(
        &self,
        traj: Option<(&Trajectory, f64)>,
        regions: &[SafetyRegion],
        limits: &AdpLimits,
        limits_changed: bool,
        off_track: f64,
    ) -> Decision {
        if limits_changed {
            if let Mission::Loiter { radius, speed, .. } = self.mission {
                let req =
                    required_radius(speed, limits, self.cfg.vertices) * self.cfg.retask_margin;
                if req > radius {
                    let new = (req / self.cfg.radius_step).ceil() * self.cfg.radius_step;
                    if new > self.cfg.max_radius {
                        return Decision::Abort(format!(
                            "circle needs radius {new:.0} m > max {:.0} m under the new limits",
                            self.cfg.max_radius
                        ));
                    }
                    return Decision::Retask {
                        radius: new,
                        reason: format!(
                            "turn rate {:.3} rad/s cannot hold radius {radius:.0} m at {speed} m/s",
                            limits.turn_rate_max
                        ),
                    };
                }
            }
            return Decision::Replan("ADP limits changed".into());
        }
        let Some((tr, t)) = traj else {
            return Decision::Replan("initial plan".into());
        };
        if off_track > self.cfg.max_off_track {
            return Decision::Replan(format!("{off_track:.1} m off the trajectory"));
        }
        if let Some((id, s)) = tr.first_conflict(t, regions) {
            return Decision::Replan(format!("obstacle {id} on the path at s = {s:.0} m"));
        }
        Decision::Continue
    }

    /// Applies a re-task: new circle radius, route rebuilt from `pose` with the laps left.
    pub fn retask(&mut self, radius: f64, pose: &Pose) {
        if let Mission::Loiter {
            centre,
            laps,
            speed,
            ..
        } = self.mission
        {
            let n = self.cfg.vertices as f64;
            let left = ((self.route.len().saturating_sub(self.next)) as f64 / n)
                .max(1.0)
                .min(laps);
            self.mission = Mission::Loiter {
                centre,
                radius,
                laps: left,
                speed,
            };
            self.build_route(pose);
        }
    }

    /// Conflict resolution: APP + ATG from `pose` through the remaining route.
    pub fn plan(
        &self,
        pose: &Pose,
        obstacles: &[ObstacleConstraint],
        limits: &AdpLimits,
        app: &AppConfig,
        atg: &AtgConfig,
        seed: u64,
    ) -> Result<(Plan, Trajectory), MatrixError> {
        let route = self.remaining();
        if route.is_empty() {
            return Err(MatrixError::Infeasible("route completed".into()));
        }
        let mut lim = *limits;
        if let Mission::Loiter { speed, .. } = self.mission {
            lim.v_max = lim.v_max.min(speed);
            if lim.v_min >= lim.v_max {
                return Err(MatrixError::Infeasible(format!(
                    "mission speed {speed} is not above v_min {}",
                    lim.v_min
                )));
            }
        }
        let regions: Vec<SafetyRegion> = obstacles
            .iter()
            .map(|o| o.safety_region(app.margin, app.n_sigma))
            .collect();
        let other = match app.planner {
            PlannerKind::Rrt => PlannerKind::Voronoi,
            PlannerKind::Voronoi => PlannerKind::Rrt,
        };
        let attempts = [
            (app.planner, app.buffer, seed),
            (app.planner, app.buffer, seed.wrapping_add(1)),
            (other, app.buffer, seed),
            (app.planner, 0.0, seed.wrapping_add(2)),
        ];
        let v0 = pose.speed.min(lim.v_max);
        let dir = [pose.heading.cos(), pose.heading.sin()];
        let leads: Vec<Option<f64>> = {
            // the lead-in keeps the heading continuous; without one the new path may start
            // in another direction, acceptable only when (nearly) hovering
            let l = (v0 * self.cfg.lead_time).max(3.0);
            let mut v = vec![Some(1.5 * l), Some(l), Some(0.5 * l), Some(0.25 * l)];
            if v0 < 1.0 {
                v.push(None);
            }
            v
        };
        let mut last_err = None;
        let mut best: Option<(Plan, Trajectory)> = None;
        for &(planner, buffer, sd) in &attempts {
            let cfg = AppConfig {
                planner,
                buffer,
                ..*app
            };
            for lead in &leads {
                let lead_pt =
                    lead.map(|l| [pose.p[0] + l * dir[0], pose.p[1] + l * dir[1], pose.p[2]]);
                let plan = match plan_route(pose.p, lead_pt, route, obstacles, &cfg, sd) {
                    Ok(p) => p,
                    Err(e @ MatrixError::StartInObstacle { .. }) => return Err(e),
                    Err(e) => {
                        last_err = Some(e);
                        continue;
                    }
                };
                let fr = fit(&plan.waypoints, &lim, v0, lim.v_min, &regions, atg);
                match fr {
                    Ok(tr) => {
                        // accept when the plan can start at the current speed
                        let ok = tr.sample(0.0).speed >= v0 - 0.5;
                        if ok {
                            return Ok((plan, tr));
                        }
                        let better = best
                            .as_ref()
                            .is_none_or(|(_, b)| b.sample(0.0).speed < tr.sample(0.0).speed);
                        if better {
                            best = Some((plan, tr));
                        }
                    }
                    Err(e) => last_err = Some(e),
                }
            }
            if best.is_some() {
                break;
            }
        }
        best.ok_or_else(|| last_err.unwrap_or_else(|| MatrixError::Infeasible("no plan".into())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matrix::app::Workspace;

    fn pose(x: f64, y: f64, h: f64, v: f64) -> Pose {
        Pose {
            p: [x, y, 30.0],
            heading: h,
            speed: v,
        }
    }

    fn app() -> AppConfig {
        AppConfig {
            margin: 2.0,
            buffer: 3.0,
            n_sigma: 3.0,
            planner: PlannerKind::Rrt,
            bounds: Workspace {
                min: DVec2::splat(-200.0),
                max: DVec2::splat(200.0),
            },
        }
    }

    #[test]
    fn required_radius_grows_as_turn_rate_drops() {
        let l = AdpLimits::default();
        let r1 = required_radius(8.0, &l, 16);
        let r2 = required_radius(
            8.0,
            &AdpLimits {
                turn_rate_max: 0.15,
                ..l
            },
            16,
        );
        assert!(
            r1 > 8.0 / 0.5 && r2 > 8.0 / 0.15 && r2 > 1.5 * r1,
            "{r1} {r2}"
        );
    }

    #[test]
    fn loiter_circle_flyable_at_speed_when_radius_suffices() {
        let l = AdpLimits::default();
        let r = required_radius(8.0, &l, 16) * 1.1;
        let m = Mission::Loiter {
            centre: [0.0, 0.0, 30.0],
            radius: r,
            laps: 1.0,
            speed: 8.0,
        };
        let start = pose(-150.0, 0.0, 0.0, 0.0);
        let adm = Adm::new(m, AdmConfig::default(), &start).unwrap();
        let (_, tr) = adm
            .plan(&start, &[], &l, &app(), &AtgConfig::default(), 1)
            .unwrap();
        // once on the circle the speed stays at the mission speed
        let t_on = tr.time_at_s(tr.waypoint_s()[3]);
        let t_off = tr.time_at_s(tr.waypoint_s()[tr.waypoints.len() - 2]);
        let mut t = t_on;
        while t < t_off {
            assert!(tr.sample(t).speed > 8.0 * 0.99, "slowed at t = {t}");
            t += 0.5;
        }
    }

    #[test]
    fn rules_retask_replan_abort() {
        let l = AdpLimits::default();
        let m = Mission::Loiter {
            centre: [0.0, 0.0, 30.0],
            radius: 50.0,
            laps: 2.0,
            speed: 8.0,
        };
        let p = pose(50.0, 0.0, PI / 2.0, 8.0);
        let adm = Adm::new(m, AdmConfig::default(), &p).unwrap();
        assert_eq!(
            adm.decide(None, &[], &l, false, 0.0),
            Decision::Replan("initial plan".into())
        );
        let low = AdpLimits {
            turn_rate_max: 0.15,
            ..l
        };
        match adm.decide(None, &[], &low, true, 0.0) {
            Decision::Retask { radius, .. } => {
                assert!(radius > 50.0 && radius % 5.0 == 0.0);
                assert!(radius >= required_radius(8.0, &low, 16));
            }
            d => panic!("{d:?}"),
        }
        let crippled = AdpLimits {
            turn_rate_max: 0.02,
            ..l
        };
        assert!(matches!(
            adm.decide(None, &[], &crippled, true, 0.0),
            Decision::Abort(_)
        ));
        // goto: obstacle appearing on the path triggers a re-plan
        let g = Adm::new(
            Mission::GoTo {
                goal: [100.0, 0.0, 30.0],
            },
            AdmConfig::default(),
            &pose(-100.0, 0.0, 0.0, 0.0),
        )
        .unwrap();
        let (_, tr) = g
            .plan(
                &pose(-100.0, 0.0, 0.0, 0.0),
                &[],
                &l,
                &app(),
                &AtgConfig::default(),
                1,
            )
            .unwrap();
        let obs = ObstacleConstraint::new(4, [0.0, 0.0, 30.0], [5.0, 5.0, 30.0]);
        let reg = [obs.safety_region(2.0, 3.0)];
        assert!(matches!(
            g.decide(Some((&tr, 1.0)), &reg, &l, false, 0.0),
            Decision::Replan(_)
        ));
        assert_eq!(
            g.decide(Some((&tr, 1.0)), &[], &l, false, 0.0),
            Decision::Continue
        );
        let (plan, tr2) = g
            .plan(
                &pose(-100.0, 0.0, 0.0, 0.0),
                &[obs],
                &l,
                &app(),
                &AtgConfig::default(),
                1,
            )
            .unwrap();
        assert!(plan.detours == 1 && tr2.first_conflict(0.0, &reg).is_none());
        // start inside: immediate error
        let e = g
            .plan(
                &pose(1.0, 0.0, 0.0, 0.0),
                &[obs],
                &l,
                &app(),
                &AtgConfig::default(),
                1,
            )
            .unwrap_err();
        assert!(matches!(e, MatrixError::StartInObstacle { id: 4, .. }));
    }

    #[test]
    fn bad_missions_are_errors() {
        let p = pose(0.0, 0.0, 0.0, 0.0);
        let m = Mission::Loiter {
            centre: [0.0, 0.0, 30.0],
            radius: f64::NAN,
            laps: 1.0,
            speed: 8.0,
        };
        assert!(Adm::new(m, AdmConfig::default(), &p)
            .unwrap_err()
            .to_string()
            .contains("mission.radius"));
        let m = Mission::GoTo {
            goal: [0.0, f64::INFINITY, 0.0],
        };
        assert!(Adm::new(m, AdmConfig::default(), &p).is_err());
    }
}
