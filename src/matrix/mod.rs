//! MATRIX planning layers (SPEC Part 3; paper 001 section 2).
//!
//! ```text
//! ObstacleSource ──▶ ADM (decisions) ──▶ APP (waypoints + safe sets) ──▶ ATG (trajectory) ──▶ vehicle
//!   (VISTA or          ▲   re-plan / re-task / abort                                          │
//!    ground truth)     └──────────── ADP (achievable dynamic performance) ◀───────────────────┘
//! ```
//!
//! * [`adp`]: the vehicle's current limits ([`adp::AdpLimits`]) and an on-line limit
//!   detector that lowers them when a channel saturates (the paper's rudder lock).
//! * [`app`]: path planning. Two planners behind [`app::PathPlanner`]: RRT-Connect with
//!   shortcut smoothing (`rrt.rs`) and a Voronoi roadmap from a Delaunay triangulation of
//!   obstacle boundary samples (`voronoi.rs`). Output: waypoints with safe-set radii.
//! * [`atg`]: a time-parameterised G2 trajectory through the waypoints (lines joined by
//!   pairs of cubic Bézier spirals) with a time-optimal speed profile under the ADP limits,
//!   checked against the obstacles after fitting.
//! * [`adm`]: the decision rules (re-plan, re-task to a larger circle, abort).
//! * [`sim`]: the closed loop with a kinematic UAV (`vigil matrix sim`).
//!
//! Frames: x east, y north, z up (metres, seconds, radians; heading from +x, CCW).
//! Planning is 2.5-D: paths are planned in the horizontal plane, altitude is interpolated
//! along them, and every obstacle whose vertical extent overlaps the altitude band of the
//! plan is treated as a vertical prism of its horizontal ellipse (conservative).

#![allow(non_snake_case)]

pub mod adm;
pub mod adp;
pub mod app;
pub mod atg;
pub(crate) mod rrt; // behind `app::PathPlanner`
pub mod sim;
pub mod vista_source;
pub(crate) mod voronoi; // behind `app::PathPlanner`

use glam::DVec2;
use std::path::PathBuf;

/// Errors of the MATRIX layers. Infeasible missions are errors, never panics.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MatrixError {
    /// An ADP limit is not finite or out of its range.
    #[error("ADP limit {field} = {value} is invalid ({reason})")]
    InvalidLimit {
        /// The limit's name.
        field: &'static str,
        /// The rejected value.
        value: f64,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// An obstacle has a non-finite or out-of-range field.
    #[error("obstacle {index} (id {id}): field {field} is invalid ({reason})")]
    InvalidObstacle {
        /// Position of the obstacle in the input list.
        index: usize,
        /// The obstacle's id.
        id: u32,
        /// The field's name.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A waypoint (or the start or lead-in point) is not finite.
    #[error("waypoint {index}: field {field} is invalid ({reason})")]
    InvalidWaypoint {
        /// Position of the point in its list.
        index: usize,
        /// Which point: "start", "lead", "route" or the waypoint field.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// Two consecutive waypoints coincide; `index` is the first of them.
    #[error("waypoints {index} and {} coincide (duplicated waypoint)", index + 1)]
    DuplicateWaypoint {
        /// Index of the first of the two.
        index: usize,
    },
    /// A trajectory needs at least two waypoints; holds the count given.
    #[error("a trajectory needs at least 2 waypoints, got {0}")]
    TooFewWaypoints(usize),
    /// The start lies inside obstacle `id`'s safety region.
    #[error("start {start:?} lies inside the safety margin of obstacle {id}")]
    StartInObstacle {
        /// The obstacle.
        id: u32,
        /// The start (m).
        start: [f64; 3],
    },
    /// A required route point lies inside obstacle `id`'s safety region.
    #[error("goal {goal:?} lies inside the safety margin of obstacle {id}")]
    GoalInObstacle {
        /// The obstacle.
        id: u32,
        /// The route point (m).
        goal: [f64; 3],
    },
    /// A point (x, y) lies outside the planning bounds.
    #[error("point {:?} is outside the workspace", point.to_array())]
    OutsideWorkspace {
        /// The point (x, y) in m.
        point: DVec2,
    },
    /// A planner found no free path.
    #[error("{planner}: no path found ({reason})")]
    NoPath {
        /// The planner's name.
        planner: &'static str,
        /// Why no path was found.
        reason: String,
    },
    /// The mission cannot be planned (the message says why).
    #[error("infeasible: {0}")]
    Infeasible(String),
    /// The fitted trajectory enters obstacle `id`'s safety region at arc length `s` (m).
    #[error("fitted trajectory enters the safety margin of obstacle {id} at s = {s:.2} m")]
    CollisionAfterFit {
        /// The obstacle.
        id: u32,
        /// Arc length (m) where the trajectory enters it.
        s: f64,
    },
    /// A configuration field is invalid.
    #[error("config field {field} is invalid ({reason})")]
    InvalidConfig {
        /// The config key.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// Writing an output file failed.
    #[error("{path}: cannot write: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Writing an image failed.
    #[error(transparent)]
    Image(#[from] crate::error::ImageError),
    /// Writing an output file failed.
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
}

/// A collision obstacle hypothesis, the input MATRIX takes from VISTA (or from the
/// ground-truth shortcut in [`sim`]).
///
/// The obstacle is the ellipsoid centred at `centre` with semi-axes `axes` (metres) along
/// its own x, y, z axes, rotated by `yaw` (radians, CCW about +z; the ellipsoid's z axis
/// stays vertical). `covariance` is the 3×3 covariance of the centre estimate (m²), if
/// known. Planning keeps out of the *safety region*: every semi-axis grown by
/// `margin + n_sigma·sqrt(λ)` where λ bounds the largest eigenvalue of `covariance`
/// (Gershgorin row sums). `id` is stable across updates of the same tracked obstacle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObstacleConstraint {
    /// Identity of the tracked obstacle, stable across updates.
    pub id: u32,
    /// Centre (x, y, z) in m.
    pub centre: [f64; 3],
    /// Semi-axes along the obstacle's own x, y, z (m, > 0).
    pub axes: [f64; 3],
    /// Rotation about +z (rad, CCW).
    pub yaw: f64,
    /// Covariance of the centre estimate (m²), if known.
    pub covariance: Option<[[f64; 3]; 3]>,
}

impl ObstacleConstraint {
    /// An axis-aligned obstacle with an exactly known centre.
    pub fn new(id: u32, centre: [f64; 3], axes: [f64; 3]) -> Self {
        Self {
            id,
            centre,
            axes,
            yaw: 0.0,
            covariance: None,
        }
    }

    /// Checks every field; `index` names the obstacle in the error.
    #[allow(clippy::needless_range_loop)]
    pub fn validate(&self, index: usize) -> Result<(), MatrixError> {
        let bad = |field: &'static str, reason: String| MatrixError::InvalidObstacle {
            index,
            id: self.id,
            field,
            reason,
        };
        if self.centre.iter().any(|v| !v.is_finite()) {
            return Err(bad("centre", format!("{:?} is not finite", self.centre)));
        }
        if self.axes.iter().any(|v| !v.is_finite() || *v <= 0.0) {
            return Err(bad(
                "axes",
                format!("{:?} must be finite and > 0", self.axes),
            ));
        }
        if !self.yaw.is_finite() {
            return Err(bad("yaw", "not finite".into()));
        }
        if let Some(P) = &self.covariance {
            for i in 0..3 {
                for j in 0..3 {
                    if !P[i][j].is_finite() {
                        return Err(bad("covariance", format!("entry [{i}][{j}] is not finite")));
                    }
                }
                if P[i][i] < 0.0 {
                    return Err(bad(
                        "covariance",
                        format!("negative variance at [{i}][{i}]"),
                    ));
                }
            }
            for i in 0..3 {
                for j in 0..i {
                    let tol = 1e-9 * (P[i][i].abs() + P[j][j].abs()).max(1e-12);
                    if (P[i][j] - P[j][i]).abs() > tol {
                        return Err(bad("covariance", "not symmetric".into()));
                    }
                }
            }
        }
        Ok(())
    }

    /// Upper bound on the standard deviation of the centre along any direction.
    pub(crate) fn sigma_bound(&self) -> f64 {
        match &self.covariance {
            None => 0.0,
            Some(P) => (0..3)
                .map(|i| P[i].iter().map(|v| v.abs()).sum::<f64>())
                .fold(0.0, f64::max)
                .sqrt(),
        }
    }

    /// The safety region: semi-axes grown by `margin + n_sigma·σ`.
    pub fn safety_region(&self, margin: f64, n_sigma: f64) -> SafetyRegion {
        let g = margin + n_sigma * self.sigma_bound();
        SafetyRegion {
            id: self.id,
            centre: self.centre,
            axes: [self.axes[0] + g, self.axes[1] + g, self.axes[2] + g],
            yaw: self.yaw,
        }
    }
}

/// An obstacle ellipsoid already grown by its margin: the set planning keeps out of.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyRegion {
    /// Identity of the obstacle it grows.
    pub id: u32,
    /// Centre (x, y, z) in m.
    pub centre: [f64; 3],
    /// Grown semi-axes (m).
    pub axes: [f64; 3],
    /// Rotation about +z (rad, CCW).
    pub yaw: f64,
}

impl SafetyRegion {
    /// Scaled radius of `p`: < 1 inside, 1 on the surface, > 1 outside.
    pub(crate) fn scaled_radius(&self, p: [f64; 3]) -> f64 {
        let (s, c) = self.yaw.sin_cos();
        let dx = p[0] - self.centre[0];
        let dy = p[1] - self.centre[1];
        let lx = c * dx + s * dy;
        let ly = -s * dx + c * dy;
        let lz = p[2] - self.centre[2];
        ((lx / self.axes[0]).powi(2) + (ly / self.axes[1]).powi(2) + (lz / self.axes[2]).powi(2))
            .sqrt()
    }

    /// Whether `p` lies strictly inside the region.
    pub fn contains(&self, p: [f64; 3]) -> bool {
        self.scaled_radius(p) < 1.0
    }

    /// Whether the vertical extent overlaps the altitude band `[z0, z1]`.
    pub fn overlaps_band(&self, z0: f64, z1: f64) -> bool {
        self.centre[2] - self.axes[2] <= z1 && self.centre[2] + self.axes[2] >= z0
    }

    /// The horizontal ellipse (the prism cross-section used by the 2.5-D planners).
    pub fn ellipse(&self) -> Ellipse2 {
        Ellipse2::new(
            self.id,
            DVec2::new(self.centre[0], self.centre[1]),
            self.axes[0],
            self.axes[1],
            self.yaw,
        )
    }

    /// Grows every semi-axis by `g` metres.
    pub fn grown(&self, g: f64) -> Self {
        Self {
            axes: [self.axes[0] + g, self.axes[1] + g, self.axes[2] + g],
            ..*self
        }
    }
}

/// A filled ellipse in the horizontal plane with collision predicates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ellipse2 {
    /// Identity of the obstacle it is the cross-section of.
    pub id: u32,
    /// Centre (x, y) in m.
    pub c: DVec2,
    /// Semi-axis along the ellipse's own x (m, > 0).
    pub a: f64,
    /// Semi-axis along the ellipse's own y (m, > 0).
    pub b: f64,
    /// Rotation of the own x axis from +x (rad, CCW).
    pub yaw: f64,
    cos: f64,
    sin: f64,
}

impl Ellipse2 {
    /// An ellipse centred at `c` with semi-axes `a`, `b` rotated by `yaw`.
    pub fn new(id: u32, c: DVec2, a: f64, b: f64, yaw: f64) -> Self {
        let (sin, cos) = yaw.sin_cos();
        Self {
            id,
            c,
            a,
            b,
            yaw,
            cos,
            sin,
        }
    }

    /// `p` in the ellipse's unit-circle coordinates.
    #[inline]
    pub fn to_unit(&self, p: DVec2) -> DVec2 {
        let d = p - self.c;
        DVec2::new(
            (self.cos * d.x + self.sin * d.y) / self.a,
            (-self.sin * d.x + self.cos * d.y) / self.b,
        )
    }

    /// Scaled radius (< 1 inside).
    #[inline]
    pub(crate) fn rho(&self, p: DVec2) -> f64 {
        self.to_unit(p).length()
    }

    /// Whether `p` lies strictly inside (`rho(p) < 1`).
    #[inline]
    pub fn contains(&self, p: DVec2) -> bool {
        self.rho(p) < 1.0
    }

    /// Lower bound on the Euclidean distance from an outside point to the ellipse:
    /// `(ρ − 1)·min(a, b)` (support-function argument); 0 inside.
    pub(crate) fn clearance_lb(&self, p: DVec2) -> f64 {
        ((self.rho(p) - 1.0) * self.a.min(self.b)).max(0.0)
    }

    /// Whether the closed segment `p`–`q` meets the (open) ellipse.
    pub(crate) fn segment_hits(&self, p: DVec2, q: DVec2) -> bool {
        let u = self.to_unit(p);
        let v = self.to_unit(q);
        seg_dist2_origin(u, v) < 1.0
    }

    /// Whether the filled triangle `p q r` meets the ellipse.
    pub(crate) fn triangle_hits(&self, p: DVec2, q: DVec2, r: DVec2) -> bool {
        let (u, v, w) = (self.to_unit(p), self.to_unit(q), self.to_unit(r));
        if seg_dist2_origin(u, v) < 1.0
            || seg_dist2_origin(v, w) < 1.0
            || seg_dist2_origin(w, u) < 1.0
        {
            return true;
        }
        // origin inside the triangle?
        let s1 = u.perp_dot(v);
        let s2 = v.perp_dot(w);
        let s3 = w.perp_dot(u);
        (s1 >= 0.0 && s2 >= 0.0 && s3 >= 0.0) || (s1 <= 0.0 && s2 <= 0.0 && s3 <= 0.0)
    }

    /// `n` points on the boundary (used by the Voronoi planner and the plots).
    pub fn boundary(&self, n: usize) -> Vec<DVec2> {
        (0..n)
            .map(|i| {
                let t = i as f64 / n as f64 * std::f64::consts::TAU;
                let (x, y) = (self.a * t.cos(), self.b * t.sin());
                DVec2::new(
                    self.c.x + self.cos * x - self.sin * y,
                    self.c.y + self.sin * x + self.cos * y,
                )
            })
            .collect()
    }
}

/// Squared distance from the origin to the segment `u`–`v`.
#[inline]
fn seg_dist2_origin(u: DVec2, v: DVec2) -> f64 {
    let d = v - u;
    let dd = d.length_squared();
    let t = if dd > 0.0 {
        (-u.dot(d) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (u + d * t).length_squared()
}

/// The horizontal part (x, y) of a point (x, y, z): planning is 2.5-D, positions stay
/// `[f64; 3]` and the planners work on `glam::DVec2`.
#[inline]
pub(crate) fn xy(p: [f64; 3]) -> DVec2 {
    glam::DVec3::from(p).truncate()
}

pub use crate::geometry::wrap_angle;

/// Vehicle pose as the layers see it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Position (x, y, z) in m.
    pub p: [f64; 3],
    /// Heading (rad, from +x, CCW).
    pub heading: f64,
    /// Horizontal speed (m/s).
    pub speed: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::dvec2;

    #[test]
    fn ellipse_predicates() {
        let e = Ellipse2::new(0, dvec2(10.0, 0.0), 4.0, 2.0, 0.5);
        assert!(e.contains(dvec2(10.0, 0.0)));
        assert!(!e.contains(dvec2(20.0, 0.0)));
        assert!(e.segment_hits(dvec2(0.0, 0.0), dvec2(20.0, 0.0)));
        assert!(!e.segment_hits(dvec2(0.0, 6.0), dvec2(20.0, 6.0)));
        assert!(e.triangle_hits(dvec2(0.0, -20.0), dvec2(0.0, 20.0), dvec2(30.0, 0.0)));
        assert!(!e.triangle_hits(dvec2(0.0, 10.0), dvec2(5.0, 10.0), dvec2(0.0, 15.0)));
        // the clearance lower bound never exceeds the true distance (brute force)
        let pts = e.boundary(4000);
        for q in [[20.0, 3.0], [10.0, 9.0], [3.0, -4.0], [14.5, 2.0]].map(DVec2::from) {
            let d = pts
                .iter()
                .map(|p| p.distance(q))
                .fold(f64::INFINITY, f64::min);
            assert!(
                e.clearance_lb(q) <= d + 1e-6,
                "{q:?}: {} > {d}",
                e.clearance_lb(q)
            );
            assert!(e.clearance_lb(q) > 0.0);
        }
    }

    #[test]
    fn obstacle_validation_and_safety_region() {
        let mut o = ObstacleConstraint::new(3, [0.0, 0.0, 10.0], [2.0, 3.0, 10.0]);
        assert!(o.validate(0).is_ok());
        o.covariance = Some([[4.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        let s = o.safety_region(1.0, 3.0);
        assert!((s.axes[0] - (2.0 + 1.0 + 6.0)).abs() < 1e-12);
        assert!(s.contains([8.9, 0.0, 10.0]) && !s.contains([9.1, 0.0, 10.0]));
        o.centre[1] = f64::NAN;
        let e = o.validate(7).unwrap_err().to_string();
        assert!(e.contains("obstacle 7") && e.contains("centre"), "{e}");
        let mut o = ObstacleConstraint::new(1, [0.0; 3], [1.0, 0.0, 1.0]);
        assert!(o.validate(0).unwrap_err().to_string().contains("axes"));
        o.axes[1] = 1.0;
        o.covariance = Some([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        assert!(o.validate(0).unwrap_err().to_string().contains("symmetric"));
    }

    #[test]
    fn wrap() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
    }
}
