//! The full closed loop: each sensing step renders the stereo pair the UAV's cameras would
//! see of the scene ([`crate::vista::sim::render`]), runs the VISTA pipeline
//! ([`crate::pipeline::vista::VistaPipeline`]: SAD stereo → fovea → min-cut segmentation →
//! obstacle reconstruction → Kalman tracks) and hands VISTA's obstacle hypotheses to
//! MATRIX as [`ObstacleConstraint`]s.
//!
//! Conversion: VISTA reports a centre (inertial frame), semi-axes (width, height, depth in
//! the camera frame) and the centre covariance. MATRIX takes the centre and the covariance
//! as they are, the depth as the semi-axis along the line of sight (`yaw` = its bearing),
//! the width across it and the height as the vertical semi-axis; ids are VISTA track ids
//! offset by `VISTA_ID_OFFSET`. As in the paper, only *collision* obstacle hypotheses
//! (inside VISTA's collision volume ahead of the vehicle) are handed over by default, and
//! MATRIX remembers them once seen. Only hypotheses within `max_range` (default 35 m) are
//! handed over: VISTA's range error grows as r²/(b·f) (20 m at 50 m), and a hypothesis that
//! vague would block the whole corridor.
//!
//! Scene: the true obstacles are rendered as textured ellipsoids over a textured ground
//! under fixed daylight. Camera: the left camera at the vehicle position, looking along
//! the heading, level; `b·f` as the VISTA simulator's default (127 m·px) at any width.

use super::sim::{ObstacleSource, Pose};
use super::ObstacleConstraint;
use crate::gpu::Exec;
use crate::image::Gray8;
use crate::pipeline::vista::{VistaParams, VistaPipeline};
use crate::vista::obstacles::{CameraPose, StereoGeometry};
use crate::vista::sim::render::{Ground, Lighting, Material, Object, Shape, View, World};
use crate::vista::tracker::Tracker;
use glam::Vec3;

/// Added to VISTA track ids so they never collide with other sources' ids.
pub(crate) const VISTA_ID_OFFSET: u32 = 10_000;

/// An [`ObstacleSource`] that renders stereo pairs and runs VISTA.
pub struct VistaSource {
    world: World,
    geo: StereoGeometry,
    width: usize,
    height: usize,
    pipe: VistaPipeline,
    params: VistaParams,
    tracker: Tracker,
    /// Frames processed.
    pub frames: usize,
    /// Mean VISTA time per frame (ms), rendering excluded.
    pub mean_ms: f64,
    /// Last pipeline error (that sensing step fails: see [`ObstacleSource::sense`]).
    pub last_error: Option<String>,
    /// Frames whose pipeline failed.
    pub failures: usize,
    /// Hypotheses farther than this (m) are not handed over (range error ∝ r²).
    pub max_range: f64,
    /// Hand over only collision obstacle hypotheses (inside VISTA's collision volume), as
    /// in the paper; `false` hands over every confirmed hypothesis.
    pub collision_only: bool,
}

impl VistaSource {
    /// Scene of `truth` seen by `width × height` cameras; GPU stages on `exec`.
    pub fn new(
        truth: &[ObstacleConstraint],
        exec: &Exec,
        width: usize,
        height: usize,
    ) -> Result<Self, String> {
        crate::image::check_size("vista source camera", width, height)
            .map_err(|e| e.to_string())?;
        let f = 635.0 * width as f64 / 640.0;
        let geo = StereoGeometry {
            f,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
            baseline: 127.0 / f,
        };
        let objects = truth
            .iter()
            .enumerate()
            .map(|(i, o)| Object {
                shape: Shape::Ellipsoid {
                    c: Vec3::new(o.centre[0] as f32, o.centre[1] as f32, o.centre[2] as f32),
                    r: Vec3::new(
                        o.axes[0].max(o.axes[1]) as f32,
                        o.axes[0].max(o.axes[1]) as f32,
                        o.axes[2] as f32,
                    ),
                },
                mat: Material {
                    albedo: 0.15 + 0.05 * (i % 3) as f32,
                    contrast: 0.6,
                    scale: 0.4,
                    seed: 0x0b57 + i as u32,
                },
            })
            .collect();
        let sun = Vec3::new(0.3, -0.5, 0.8).normalize();
        let world = World {
            ground: Ground {
                albedo: 0.38,
                seed: 0x6a0d,
            },
            light: Lighting {
                sun,
                sun_strength: 0.6,
                ambient: 0.38,
                exposure: 255.0,
                sky_horizon: 125.0,
                sky_zenith: 100.0,
                clouds: 6.0,
                haze: 1500.0,
            },
            objects,
        };
        let params = VistaParams::for_width(width);
        let tracker = Tracker::new(params.tracker).map_err(|e| e.to_string())?;
        Ok(Self {
            world,
            geo,
            width,
            height,
            pipe: VistaPipeline::new(exec),
            params,
            tracker,
            frames: 0,
            mean_ms: 0.0,
            last_error: None,
            failures: 0,
            max_range: 35.0,
            collision_only: true,
        })
    }

    fn camera(pose: &Pose) -> CameraPose {
        CameraPose {
            position: pose.p,
            heading_deg: 90.0 - pose.heading.to_degrees(),
            pitch_deg: 0.0,
            roll_deg: 0.0,
        }
    }

    /// Renders camera `dx` metres to the right of the left camera.
    pub fn render(&self, cam: &CameraPose, dx: f64) -> Gray8 {
        let (r, d, f) = cam.axes();
        let v = |a: [f64; 3]| Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32);
        let c = [
            cam.position[0] + r[0] * dx,
            cam.position[1] + r[1] * dx,
            cam.position[2] + r[2] * dx,
        ];
        let view = View {
            centre: v(c),
            right: v(r),
            down: v(d),
            forward: v(f),
            f: self.geo.f as f32,
            cx: self.geo.cx as f32,
            cy: self.geo.cy as f32,
            width: self.width,
            height: self.height,
        };
        let mut buf = Vec::new();
        self.world.render(&view, &mut buf);
        Gray8 {
            width: self.width,
            height: self.height,
            data: buf
                .iter()
                .map(|g| g.round().clamp(0.0, 255.0) as u8)
                .collect(),
        }
    }
}

impl ObstacleSource for VistaSource {
    fn name(&self) -> &'static str {
        "vista"
    }

    fn sense(&mut self, pose: &Pose, t: f64) -> Result<Vec<ObstacleConstraint>, String> {
        let cam = Self::camera(pose);
        let left = self.render(&cam, 0.0);
        let right = self.render(&cam, self.geo.baseline);
        let clock = std::time::Instant::now();
        let out = self.pipe.process(
            &left,
            &right,
            &self.geo,
            &cam,
            t,
            &self.params,
            &mut self.tracker,
        );
        let ms = clock.elapsed().as_secs_f64() * 1e3;
        self.frames += 1;
        self.mean_ms += (ms - self.mean_ms) / self.frames as f64;
        match out {
            Ok(fo) => {
                self.last_error = None;
                Ok(fo
                    .obstacles
                    .iter()
                    .filter(|o| {
                        (o.collision || !self.collision_only)
                            && o.range <= self.max_range
                            && o.position
                                .iter()
                                .chain(o.axes.iter())
                                .all(|v| v.is_finite())
                    })
                    .map(|o| {
                        // depth along the line of sight, width across it, height vertical
                        let los = (o.position[1] - pose.p[1]).atan2(o.position[0] - pose.p[0]);
                        ObstacleConstraint {
                            id: VISTA_ID_OFFSET + (o.id % 1_000_000) as u32,
                            centre: o.position,
                            axes: [o.axes[2].max(0.1), o.axes[0].max(0.1), o.axes[1].max(0.1)],
                            yaw: los,
                            covariance: Some(o.cov),
                        }
                    })
                    .collect())
            }
            Err(e) => {
                self.failures += 1;
                self.last_error = Some(e.to_string());
                Err(format!("VISTA frame {} at t = {t:.1} s: {e}", self.frames))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matrix::adm::Mission;
    use crate::matrix::app::PlannerKind;
    use crate::matrix::sim::{random_scenario, run, Outcome};

    #[test]
    fn vista_in_the_loop_detects_and_avoids_a_pole() {
        // straight 70 m flight at 6 m/s with one pole on the line, VISTA at 256×192 / 1 Hz
        let mut scn = random_scenario(1, 1, PlannerKind::Rrt);
        scn.start.p = [-30.0, 0.0, 6.0];
        scn.start.heading = 0.0;
        scn.mission = Mission::GoTo {
            goal: [40.0, 0.0, 6.0],
        };
        scn.obstacles = vec![ObstacleConstraint::new(
            1,
            [10.0, 0.0, 5.0],
            [1.0, 1.0, 5.0],
        )];
        scn.config.limits.v_max = 6.0;
        scn.config.sense_period = 1.0;
        scn.config.dt = 0.1;
        scn.config.t_max = 40.0;
        let mut src = VistaSource::new(&scn.obstacles, &Exec::Cpu, 256, 192).unwrap();
        let res = run(&scn, &mut src).unwrap();
        eprintln!(
            "vista frames {} mean {:.1} ms, err {:?}; events: {:?}",
            src.frames,
            src.mean_ms,
            src.last_error,
            res.events
                .iter()
                .map(|e| (e.t, e.kind, e.detail.clone()))
                .collect::<Vec<_>>()
        );
        assert!(res.count("popup") >= 1, "VISTA reported no obstacle");
        assert!(res.count("replan") >= 1);
        assert_eq!(res.outcome, Outcome::Completed);
        assert_eq!(res.stats().sensor_failures, 0);
        assert!(res.min_margin_ratio() >= 1.0, "{}", res.min_margin_ratio());
    }

    #[test]
    fn failed_vista_frames_abort_the_mission_and_are_counted() {
        // 16×12 cameras: every VISTA frame fails (too small for the SAD window / fovea).
        // Before: each failure became "no obstacles" and the run reported `completed`.
        let mut scn = random_scenario(1, 1, PlannerKind::Rrt);
        scn.start.p = [-30.0, 0.0, 6.0];
        scn.start.heading = 0.0;
        scn.mission = Mission::GoTo {
            goal: [40.0, 0.0, 6.0],
        };
        scn.obstacles = vec![ObstacleConstraint::new(
            1,
            [10.0, 0.0, 5.0],
            [1.0, 1.0, 5.0],
        )];
        scn.config.sense_period = 1.0;
        scn.config.t_max = 40.0;
        let mut src = VistaSource::new(&scn.obstacles, &Exec::Cpu, 16, 12).unwrap();
        let res = run(&scn, &mut src).unwrap();
        let st = res.stats();
        assert!(src.failures >= 1 && src.last_error.is_some());
        assert_eq!(st.sensor_failures, src.failures);
        assert!(matches!(res.outcome, Outcome::Aborted(ref r) if r.contains("sensor failure")));
        assert_ne!(st.outcome, "completed");
        assert!(res.count("abort") >= 1);
        // It aborted at the first sensing step: the vehicle never flew towards the pole.
        assert!(res.flown_length() < 1.0, "{}", res.flown_length());
    }
}
