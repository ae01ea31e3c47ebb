//! Stereo flight simulator (`vigil sim stereo`): a calibrated, rectified stereo sequence of
//! a UAV approaching an obstacle at constant velocity and altitude, with ground truth.
//!
//! # Scene
//! World frame x east, y north, z up (metres), ground `z = 0`; the obstacle stands at the
//! origin. The flight starts `start_range` metres before it (horizontal distance) on the
//! compass `heading` and flies straight at it at `altitude` until `end_range` (default
//! 50 ft = 15.24 m, the paper's closest point). Around the flight corridor: round hay
//! bales, vehicles, boxes, tarpaulins and trees at least `corridor_clear` metres to the
//! side, and a tree line 150–230 m beyond the obstacle. Lighting (sun azimuth/elevation,
//! ambient level, sky) and all textures come from `seed`.
//!
//! The paper's obstacles (inches converted at 0.0254 m):
//! * **sign** — a 40″×30″ (1.016 × 0.762 m) white foam-core panel, 0.5″ thick, on top of a
//!   21 ft (6.40 m), 0.75″ pole; the panel's top edge is flush with the pole top, so its
//!   centre is at 6.02 m.
//! * **pole** — a 90″×20″ (2.286 × 0.508 m) black foam-core panel (the top section of a
//!   20″ telephone pole), raised on a 0.75″ support so its centre is also at 6.02 m.
//!
//! The default altitude is that centre height: the UAV is on a collision course.
//!
//! # Stereo geometry **\[choice\]**
//! Range resolution is Δr(r) = r²/(b·f). The paper reports ±6 ft at 50 ft, i.e.
//! Δr(15.24 m) = 1.83 m for one pixel of disparity, so b·f = 15.24²/1.83 ≈ 127 m·px.
//! The defaults are 640×480, f = 635 px (53.5° horizontal field of view) and
//! b = 0.20 m: b·f = 127 m·px, Δr(15.24 m) = 1.829 m = 6.0 ft, disparity 8.3 px at 50 ft
//! and 2.1 px at 60 m. At reduced image sizes keep b·f: f scales with the width
//! ([`FlightParams::scaled`] doubles b when it halves f).
//!
//! The left camera is the reference: poses and ground truth are the left camera's, the
//! right camera sits `b` along the camera x axis (disparity `d = u_L − u_R = f·b/Z`).
//! The images are rectified and distortion free by construction.

#![allow(non_snake_case)]

pub mod render;
pub mod sequence;

use crate::error::ImageError;
use crate::image::Gray8;
use crate::vista::obstacles::CameraPose;
use glam::{DVec3, Vec3};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use render::{Ground, Lighting, Material, Object, Shape, View, World};
use std::path::PathBuf;

/// Metres per inch.
pub(crate) const INCH: f64 = 0.0254;
/// Metres per foot.
pub(crate) const FOOT: f64 = 0.3048;

/// Errors of the simulator and the sequence format.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A simulator parameter is out of range.
    #[error("invalid simulator parameter {field}: {reason}")]
    Param {
        /// The parameter.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        reason: String,
    },
    /// A sequence file has an invalid field.
    #[error("{path}: field {field}: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The field.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An image could not be read or written.
    #[error(transparent)]
    Image(#[from] ImageError),
}

/// Which obstacle stands in the flight path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObstacleKind {
    /// A 40″ × 30″ white sign panel on top of a 21 ft pole (module docs).
    Sign,
    /// A 90″ × 20″ black panel, the top of a telephone pole (module docs).
    Pole,
    /// No obstacle: the false-alarm flight.
    None,
}

impl std::str::FromStr for ObstacleKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "sign" => Ok(Self::Sign),
            "pole" => Ok(Self::Pole),
            "none" => Ok(Self::None),
            o => Err(format!("unknown obstacle '{o}' (sign, pole, none)")),
        }
    }
}

impl ObstacleKind {
    /// The CLI name ("sign", "pole" or "none").
    pub fn name(self) -> &'static str {
        match self {
            Self::Sign => "sign",
            Self::Pole => "pole",
            Self::None => "none",
        }
    }
}

/// Simulator parameters. Defaults give the paper's geometry (see the module docs).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FlightParams {
    /// The obstacle in the flight path.
    pub obstacle: ObstacleKind,
    /// Compass heading of the flight (degrees, 0 = north, 90 = east).
    pub heading_deg: f64,
    /// Ground speed (m/s).
    pub speed: f64,
    /// Frame rate (Hz).
    pub fps: f64,
    /// Camera height above ground (m).
    pub altitude: f64,
    /// Horizontal distance to the obstacle at the first frame (m).
    pub start_range: f64,
    /// Horizontal distance at the last frame (m); the frame count follows from it unless
    /// `frames` is set.
    pub end_range: f64,
    /// Number of frames (overrides `end_range`).
    pub frames: Option<usize>,
    /// Camera pitch (degrees, nose up positive).
    pub pitch_deg: f64,
    /// Seed for clutter layout, lighting and textures.
    pub seed: u64,
    /// Scene brightness factor (1 = default daylight; 0.5 = dull).
    pub brightness: f64,
    /// Gaussian image noise σ (gray levels), independent per camera and frame.
    pub noise: f64,
    /// Stereo baseline b (m).
    pub baseline: f64,
    /// Focal length f (pixels).
    pub focal: f64,
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// Clutter objects beside the corridor (the background tree line comes in addition).
    pub clutter: usize,
    /// Minimum lateral distance of clutter from the flight line (m).
    pub corridor_clear: f64,
    /// Supersampling factor per axis (1 = none).
    pub supersample: usize,
}

impl Default for FlightParams {
    fn default() -> Self {
        Self {
            obstacle: ObstacleKind::Sign,
            heading_deg: 0.0,
            speed: 4.0,
            fps: 5.0,
            altitude: SIGN_CENTRE_Z,
            start_range: 60.0,
            end_range: 50.0 * FOOT,
            frames: None,
            pitch_deg: 0.0,
            seed: 1,
            brightness: 1.0,
            noise: 1.0,
            baseline: 0.20,
            focal: 635.0,
            width: 640,
            height: 480,
            clutter: 24,
            corridor_clear: 9.0,
            supersample: 1,
        }
    }
}

/// Height of the sign panel centre above ground (m): 21 ft pole minus half the panel.
pub(crate) const SIGN_CENTRE_Z: f64 = 21.0 * FOOT - 15.0 * INCH;

impl FlightParams {
    /// The same flight at `width × height`: f scales with the width and b inversely, so
    /// b·f (and the range resolution) is unchanged.
    pub fn scaled(mut self, width: usize, height: usize) -> Self {
        let s = width as f64 / self.width as f64;
        self.focal *= s;
        self.baseline /= s;
        self.width = width;
        self.height = height;
        self
    }

    /// b·f in m·px.
    pub fn bf(&self) -> f64 {
        self.baseline * self.focal
    }

    /// Range resolution Δr(r) = r²/(b·f) (m per pixel of disparity, eq. 3).
    pub fn delta_r(&self, r: f64) -> f64 {
        r * r / self.bf()
    }

    /// Number of frames of the flight.
    pub(crate) fn frame_count(&self) -> usize {
        match self.frames {
            Some(n) => n,
            None => {
                let step = self.speed / self.fps;
                ((self.start_range - self.end_range) / step).floor() as usize + 1
            }
        }
    }

    /// Checks every field; errors name the field.
    pub fn validate(&self) -> Result<(), SimError> {
        let pos = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(SimError::Param {
                    field,
                    reason: format!("must be finite and > 0, got {v}"),
                })
            }
        };
        pos("speed", self.speed)?;
        pos("fps", self.fps)?;
        pos("altitude", self.altitude)?;
        pos("start_range", self.start_range)?;
        pos("end_range", self.end_range)?;
        pos("brightness", self.brightness)?;
        pos("baseline", self.baseline)?;
        pos("focal", self.focal)?;
        if !self.heading_deg.is_finite() {
            return Err(SimError::Param {
                field: "heading",
                reason: "not finite".into(),
            });
        }
        if !(self.pitch_deg.is_finite() && self.pitch_deg.abs() < 80.0) {
            return Err(SimError::Param {
                field: "pitch",
                reason: format!("must be within ±80°, got {}", self.pitch_deg),
            });
        }
        if !(self.noise.is_finite() && self.noise >= 0.0) {
            return Err(SimError::Param {
                field: "noise",
                reason: format!("must be ≥ 0, got {}", self.noise),
            });
        }
        if !(self.corridor_clear.is_finite() && self.corridor_clear >= 0.0) {
            return Err(SimError::Param {
                field: "corridor_clear",
                reason: "must be ≥ 0".into(),
            });
        }
        if self.frames.is_none() && self.end_range >= self.start_range {
            return Err(SimError::Param {
                field: "end_range",
                reason: format!(
                    "must be below start_range {} m, got {} m",
                    self.start_range, self.end_range
                ),
            });
        }
        if self.frame_count() == 0 || self.frame_count() > 100_000 {
            return Err(SimError::Param {
                field: "frames",
                reason: format!("{} frames (1..=100000)", self.frame_count()),
            });
        }
        let travel = self.speed / self.fps * (self.frame_count() as f64 - 1.0);
        if self.obstacle != ObstacleKind::None && travel >= self.start_range - 1.0 {
            return Err(SimError::Param {
                field: "frames",
                reason: format!(
                    "the flight ({travel:.1} m) would reach the obstacle ({} m away)",
                    self.start_range
                ),
            });
        }
        if !(16..=8192).contains(&self.width) || !(16..=8192).contains(&self.height) {
            return Err(SimError::Param {
                field: "size",
                reason: format!("{}x{} (16..=8192 per side)", self.width, self.height),
            });
        }
        if !(1..=4).contains(&self.supersample) {
            return Err(SimError::Param {
                field: "supersample",
                reason: format!("{} (1..=4)", self.supersample),
            });
        }
        Ok(())
    }
}

/// Stereo calibration of the rendered pair (rectified, no distortion).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SimCalib {
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// Focal length (pixels), same for x and y.
    pub f: f64,
    /// Principal point column (px).
    pub cx: f64,
    /// Principal point row (px).
    pub cy: f64,
    /// Baseline (m); the right camera is at +b along the camera x axis.
    pub baseline: f64,
}

impl SimCalib {
    /// Baseline × focal length (m·px): disparity d = bf / depth.
    pub fn bf(&self) -> f64 {
        self.baseline * self.f
    }
    /// Δr(r) = r²/(b·f).
    pub fn delta_r(&self, r: f64) -> f64 {
        r * r / self.bf()
    }
}

/// One object of the scene, as written to the ground truth.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SceneObject {
    /// Object index in the scene.
    pub id: usize,
    /// `sign`, `pole`, `bale`, `tree`, `vehicle`, `box`, `tarp`.
    pub kind: String,
    /// True for the obstacle in the flight path.
    pub target: bool,
    /// Centre (world, m). For the sign and pole: the panel centre.
    pub centre: [f64; 3],
    /// Size (m): width, height, depth for panels; the world bounding box extents (x, y, z)
    /// for clutter.
    pub size: [f64; 3],
    /// World bounding box (min, max) of everything the object is made of (m).
    pub aabb_min: [f64; 3],
    /// Upper corner of the world bounding box (m).
    pub aabb_max: [f64; 3],
}

/// Ground truth of one frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameTruth {
    /// Frame index.
    pub frame: usize,
    /// Time (s) since the first frame.
    pub t: f64,
    /// Left camera pose.
    pub pose: CameraPose,
    /// The target obstacle this frame (absent on an obstacle-free flight).
    pub target: Option<TargetTruth>,
}

/// The target obstacle as seen in one frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TargetTruth {
    /// Its [`SceneObject::id`].
    pub id: usize,
    /// Panel centre (world, m).
    pub centre: [f64; 3],
    /// Width, height, depth (m).
    pub size: [f64; 3],
    /// r_k = |p − p_k| (m).
    pub range: f64,
    /// Centre in camera coordinates (m).
    pub centre_cam: [f64; 3],
    /// Bounding box of the panel in the left image (u0, v0, u1, v1), pixels.
    pub bbox: [f64; 4],
    /// 2·Δr(r_k), the expected error bound (m).
    pub bound: f64,
}

/// A simulated flight: parameters, scene, poses. Frames are rendered on demand.
#[derive(Clone, Debug)]
pub struct Flight {
    /// The parameters it was built from.
    pub params: FlightParams,
    /// Stereo calibration of the rendered pair.
    pub calib: SimCalib,
    /// Every object of the scene (ground truth).
    pub objects: Vec<SceneObject>,
    world: World,
    /// Corners of the target panel (world), for its image bounding box.
    target_corners: Vec<DVec3>,
}

struct Builder {
    world: World,
    objects: Vec<SceneObject>,
    seed: u32,
}

impl Builder {
    fn mat(&mut self, albedo: f32, contrast: f32, scale: f32) -> Material {
        self.seed = self.seed.wrapping_add(0x9e37_79b9);
        Material {
            albedo,
            contrast,
            scale,
            seed: self.seed,
        }
    }

    /// Adds one logical object made of several primitives.
    fn add(
        &mut self,
        kind: &str,
        target: bool,
        centre: DVec3,
        size: [f64; 3],
        parts: Vec<Object>,
    ) -> usize {
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        for p in &parts {
            let (a, b) = p.shape.aabb();
            lo = lo.min(a);
            hi = hi.max(b);
        }
        let id = self.objects.len();
        self.objects.push(SceneObject {
            id,
            kind: kind.into(),
            target,
            centre: centre.to_array(),
            size,
            aabb_min: lo.as_dvec3().to_array(),
            aabb_max: hi.as_dvec3().to_array(),
        });
        self.world.objects.extend(parts);
        id
    }
}

fn na(p: DVec3) -> nalgebra::Vector3<f64> {
    nalgebra::Vector3::new(p.x, p.y, p.z)
}

fn v3(p: DVec3) -> Vec3 {
    p.as_vec3()
}

/// The lighting of a flight on heading `psi` (radians).
fn flight_lighting(params: &FlightParams, rng: &mut rand_pcg::Pcg64, psi: f64) -> Lighting {
    // The sun is behind the UAV (within ±50° of its back), so the obstacle's face is
    // lit as in the paper's daylight flights.
    let sun_az: f64 = psi + std::f64::consts::PI + rng.gen_range(-50f64..50.0).to_radians();
    let sun_el: f64 = rng.gen_range(25f64..60.0).to_radians();
    let sun = DVec3::new(
        sun_az.sin() * sun_el.cos(),
        sun_az.cos() * sun_el.cos(),
        sun_el.sin(),
    );
    let b = params.brightness as f32;
    Lighting {
        sun: v3(sun),
        sun_strength: rng.gen_range(0.45..0.7),
        ambient: rng.gen_range(0.3..0.45),
        exposure: 255.0 * b,
        sky_horizon: rng.gen_range(110.0..140.0) * b,
        sky_zenith: rng.gen_range(85.0..115.0) * b,
        clouds: rng.gen_range(3.0..10.0) * b,
        haze: 1500.0,
    }
}

/// The obstacle at the origin, its panel facing the UAV approaching along `fwd` (box
/// local x along `yaw`); returns the panel's corners (none without an obstacle).
fn add_obstacle(
    bld: &mut Builder,
    params: &FlightParams,
    fwd: DVec3,
    right: DVec3,
    yaw: f32,
) -> Vec<DVec3> {
    let mut target_corners = Vec::new();
    let pole_r = (0.75 * INCH / 2.0) as f32;
    let thick = 0.5 * INCH;
    match params.obstacle {
        ObstacleKind::Sign | ObstacleKind::Pole => {
            let (w, h, albedo, contrast) = if params.obstacle == ObstacleKind::Sign {
                (40.0 * INCH, 30.0 * INCH, 0.9, 0.03)
            } else {
                (20.0 * INCH, 90.0 * INCH, 0.07, 0.15)
            };
            let c = DVec3::new(0.0, 0.0, SIGN_CENTRE_Z);
            // Fixed material seeds, so the rest of the scene is the same with and
            // without the obstacle.
            let panel_mat = Material {
                albedo,
                contrast,
                scale: 0.2,
                seed: 0x0b57_0001,
            };
            let pole_mat = Material {
                albedo: 0.45,
                contrast: 0.2,
                scale: 0.1,
                seed: 0x0b57_0002,
            };
            // Panel: box local x = flight direction (thickness), y = lateral (width).
            let panel = Object {
                shape: Shape::Box {
                    c: v3(c),
                    h: Vec3::new((thick / 2.0) as f32, (w / 2.0) as f32, (h / 2.0) as f32),
                    yaw,
                },
                mat: panel_mat,
            };
            let pole_top = if params.obstacle == ObstacleKind::Sign {
                21.0 * FOOT
            } else {
                c.z - h / 2.0
            };
            let pole = Object {
                shape: Shape::Cylinder {
                    base: v3(c - DVec3::new(0.0, 0.0, c.z) + fwd * (thick / 2.0 + 0.02)),
                    axis: Vec3::Z,
                    r: pole_r,
                    len: pole_top as f32,
                },
                mat: pole_mat,
            };
            let kind = params.obstacle.name();
            bld.add(kind, true, c, [w, h, thick], vec![panel, pole]);
            for (sl, sz) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                target_corners.push(
                    c + right * (sl * w / 2.0) + DVec3::Z * (sz * h / 2.0) - fwd * (thick / 2.0),
                );
            }
        }
        ObstacleKind::None => {}
    }
    target_corners
}

/// Clutter beside the corridor, in flight coordinates (s along, l lateral).
fn add_clutter(
    bld: &mut Builder,
    rng: &mut rand_pcg::Pcg64,
    params: &FlightParams,
    fwd: DVec3,
    right: DVec3,
) {
    let at = |s: f64, l: f64, z: f64| fwd * s + right * l + DVec3::Z * z;
    let s_min = -params.start_range + 20.0;
    let mut placed: Vec<(f64, f64, f64)> = Vec::new(); // (s, l, radius)
    let mut tries = 0;
    let mut n = 0;
    while n < params.clutter && tries < params.clutter * 50 {
        tries += 1;
        let s: f64 = rng.gen_range(s_min..110.0);
        let reach = (0.45 * (s + params.end_range)).clamp(12.0, 55.0);
        let side = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
        let l = side * rng.gen_range(params.corridor_clear + 2.0..params.corridor_clear + reach);
        let kind = rng.gen_range(0..10);
        let radius = 3.5;
        if s.abs() < 8.0 && l.abs() < 8.0 {
            continue;
        }
        if placed
            .iter()
            .any(|&(ps, pl, pr)| ((ps - s).powi(2) + (pl - l).powi(2)).sqrt() < pr + radius)
        {
            continue;
        }
        placed.push((s, l, radius));
        n += 1;
        let obj_yaw = rng.gen_range(0.0..std::f32::consts::PI);
        clutter_object(bld, rng, kind, &at, (s, l), obj_yaw);
    }
}

/// One clutter object of `kind` (0–2 bale, 3–4 vehicle, 5–6 box, 7 tarpaulin, else a
/// tree) at flight coordinates `sl`; `at(s, l, z)` maps them to the world.
fn clutter_object(
    bld: &mut Builder,
    rng: &mut rand_pcg::Pcg64,
    kind: i32,
    at: &impl Fn(f64, f64, f64) -> DVec3,
    (s, l): (f64, f64),
    obj_yaw: f32,
) {
    match kind {
        0..=2 => {
            // Round bale lying on its side.
            let r = rng.gen_range(0.7..0.85);
            let len = rng.gen_range(1.2..1.6);
            let (sy, cy) = (obj_yaw as f64).sin_cos();
            let axis = DVec3::new(cy, sy, 0.0);
            let c = at(s, l, r);
            let m = bld.mat(rng.gen_range(0.45..0.6), 0.45, 0.08);
            bld.add(
                "bale",
                false,
                c,
                [len, 2.0 * r, 2.0 * r],
                vec![Object {
                    shape: Shape::Cylinder {
                        base: v3(c - axis * (len / 2.0)),
                        axis: v3(axis),
                        r: r as f32,
                        len: len as f32,
                    },
                    mat: m,
                }],
            );
        }
        3..=4 => {
            // Vehicle: body + cabin.
            let (lx, ly, lz) = (
                rng.gen_range(4.0..5.0),
                rng.gen_range(1.7..2.0),
                rng.gen_range(0.9..1.2),
            );
            let alb = rng.gen_range(0.12..0.75);
            let m = bld.mat(alb, 0.08, 0.5);
            let m2 = bld.mat(alb * 0.6, 0.1, 0.3);
            let c = at(s, l, 0.35 + lz / 2.0);
            let cab_h = rng.gen_range(0.6..0.9);
            let cab = c + DVec3::Z * (lz / 2.0 + cab_h / 2.0);
            bld.add(
                "vehicle",
                false,
                c,
                [lx, ly, lz + cab_h + 0.35],
                vec![
                    Object {
                        shape: Shape::Box {
                            c: v3(c),
                            h: Vec3::new(lx as f32 / 2.0, ly as f32 / 2.0, lz as f32 / 2.0),
                            yaw: obj_yaw,
                        },
                        mat: m,
                    },
                    Object {
                        shape: Shape::Box {
                            c: v3(cab),
                            h: Vec3::new(
                                lx as f32 / 4.0,
                                ly as f32 / 2.0 * 0.95,
                                cab_h as f32 / 2.0,
                            ),
                            yaw: obj_yaw,
                        },
                        mat: m2,
                    },
                ],
            );
        }
        5..=6 => {
            let e = rng.gen_range(0.6..1.6);
            let c = at(s, l, e);
            let m = bld.mat(rng.gen_range(0.25..0.7), 0.35, 0.15);
            bld.add(
                "box",
                false,
                c,
                [2.0 * e, 2.0 * e, 2.0 * e],
                vec![Object {
                    shape: Shape::Box {
                        c: v3(c),
                        h: Vec3::splat(e as f32),
                        yaw: obj_yaw,
                    },
                    mat: m,
                }],
            );
        }
        7 => {
            // Tarpaulin on the ground.
            let c = at(s, l, 0.03);
            let m = bld.mat(rng.gen_range(0.2..0.6), 0.1, 0.6);
            bld.add(
                "tarp",
                false,
                c,
                [4.0, 3.0, 0.06],
                vec![Object {
                    shape: Shape::Box {
                        c: v3(c),
                        h: Vec3::new(2.0, 1.5, 0.03),
                        yaw: obj_yaw,
                    },
                    mat: m,
                }],
            );
        }
        _ => {
            tree(bld, rng, at(s, l, 0.0));
        }
    }
}

impl Flight {
    /// Builds the scene and the flight. Deterministic for `params.seed`.
    pub fn new(params: FlightParams) -> Result<Self, SimError> {
        params.validate()?;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(params.seed ^ 0x5157_0000);
        let psi = params.heading_deg.to_radians();
        let fwd = DVec3::new(psi.sin(), psi.cos(), 0.0);
        let right = DVec3::new(psi.cos(), -psi.sin(), 0.0);
        let yaw = (fwd.y.atan2(fwd.x)) as f32; // box local x along the flight direction

        let light = flight_lighting(&params, &mut rng, psi);
        let mut bld = Builder {
            world: World {
                ground: Ground {
                    albedo: rng.gen_range(0.33..0.43),
                    seed: rng.gen(),
                },
                light,
                objects: Vec::new(),
            },
            objects: Vec::new(),
            seed: rng.gen(),
        };

        // The obstacle at the origin, its panel facing the approaching UAV.
        let target_corners = add_obstacle(&mut bld, &params, fwd, right, yaw);
        add_clutter(&mut bld, &mut rng, &params, fwd, right);
        // Background tree line beyond the obstacle.
        let at = |s: f64, l: f64, z: f64| fwd * s + right * l + DVec3::Z * z;
        let mut l = -140.0;
        while l < 140.0 {
            let s = rng.gen_range(150.0..230.0);
            tree(&mut bld, &mut rng, at(s, l, 0.0));
            l += rng.gen_range(6.0..14.0);
        }

        let calib = SimCalib {
            width: params.width,
            height: params.height,
            f: params.focal,
            cx: (params.width as f64 - 1.0) / 2.0,
            cy: (params.height as f64 - 1.0) / 2.0,
            baseline: params.baseline,
        };
        Ok(Self {
            params,
            calib,
            objects: bld.objects,
            world: bld.world,
            target_corners,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.params.frame_count()
    }

    /// Whether the flight has no frames.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Left camera pose at frame `k`.
    pub fn pose(&self, k: usize) -> CameraPose {
        let p = &self.params;
        let psi = p.heading_deg.to_radians();
        let fwd = DVec3::new(psi.sin(), psi.cos(), 0.0);
        let s = -p.start_range + p.speed / p.fps * k as f64;
        let pos = fwd * s + DVec3::Z * p.altitude;
        CameraPose {
            position: pos.to_array(),
            heading_deg: p.heading_deg,
            pitch_deg: p.pitch_deg,
            roll_deg: 0.0,
        }
    }

    /// The target obstacle, if any.
    pub fn target(&self) -> Option<&SceneObject> {
        self.objects.iter().find(|o| o.target)
    }

    /// Ground truth of frame `k`.
    pub fn truth(&self, k: usize) -> FrameTruth {
        let pose = self.pose(k);
        let target = self.target().map(|o| {
            let c = DVec3::from_array(o.centre);
            let pc = pose.world_to_cam(&na(c));
            let mut bb = [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ];
            for &q in &self.target_corners {
                let qc = pose.world_to_cam(&na(q));
                let u = self.calib.f * qc.x / qc.z + self.calib.cx;
                let v = self.calib.f * qc.y / qc.z + self.calib.cy;
                bb[0] = bb[0].min(u);
                bb[1] = bb[1].min(v);
                bb[2] = bb[2].max(u);
                bb[3] = bb[3].max(v);
            }
            let range = (c - DVec3::from_array(pose.position)).length();
            TargetTruth {
                id: o.id,
                centre: o.centre,
                size: o.size,
                range,
                centre_cam: [pc.x, pc.y, pc.z],
                bbox: bb,
                bound: 2.0 * self.calib.delta_r(range),
            }
        });
        FrameTruth {
            frame: k,
            t: k as f64 / self.params.fps,
            pose,
            target,
        }
    }

    fn view(&self, pose: &CameraPose, dx: f64) -> View {
        let (r, d, f) = pose.axes();
        let (r, d, f) = (DVec3::from(r), DVec3::from(d), DVec3::from(f));
        let ss = self.params.supersample as f64;
        let c = DVec3::from_array(pose.position) + r * dx;
        View {
            centre: v3(c),
            right: v3(r),
            down: v3(d),
            forward: v3(f),
            f: (self.calib.f * ss) as f32,
            cx: ((self.calib.cx + 0.5) * ss - 0.5) as f32,
            cy: ((self.calib.cy + 0.5) * ss - 0.5) as f32,
            width: self.calib.width * self.params.supersample,
            height: self.calib.height * self.params.supersample,
        }
    }

    /// Renders the rectified stereo pair (left, right) of frame `k`.
    pub fn render(&self, k: usize) -> (Gray8, Gray8) {
        (self.render_view(k, 0), self.render_view(k, 1))
    }

    /// Renders camera `cam` (0 = left, 1 = right) of frame `k`.
    pub(crate) fn render_view(&self, k: usize, cam: u64) -> Gray8 {
        let pose = self.pose(k);
        let dx = if cam == 0 { 0.0 } else { self.calib.baseline };
        let view = self.view(&pose, dx);
        let mut buf = Vec::new();
        self.world.render(&view, &mut buf);
        let (w, h) = (self.calib.width, self.calib.height);
        let ss = self.params.supersample;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(
            self.params.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (((k as u64) << 1) | cam),
        );
        let noise = if self.params.noise > 0.0 {
            Normal::new(0.0, self.params.noise).ok()
        } else {
            None
        };
        let mut data = vec![0u8; w * h];
        let inv = 1.0 / (ss * ss) as f32;
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0f32;
                for sy in 0..ss {
                    let row = (y * ss + sy) * w * ss;
                    for sx in 0..ss {
                        acc += buf[row + x * ss + sx];
                    }
                }
                let mut g = acc * inv;
                if let Some(n) = &noise {
                    g += n.sample(&mut rng) as f32;
                }
                data[y * w + x] = g.round().clamp(0.0, 255.0) as u8;
            }
        }
        Gray8 {
            width: w,
            height: h,
            data,
        }
    }
}

fn tree(bld: &mut Builder, rng: &mut rand_pcg::Pcg64, base: DVec3) {
    let trunk_h = rng.gen_range(2.0..4.5);
    let crown_r = rng.gen_range(2.0..4.0);
    let crown_h = rng.gen_range(1.0..1.6) * crown_r;
    let trunk = bld.mat(0.2, 0.3, 0.1);
    let leaves = bld.mat(rng.gen_range(0.18..0.3), 0.6, 0.25);
    let cz = trunk_h + crown_h * 0.8;
    let c = base + DVec3::Z * cz;
    bld.add(
        "tree",
        false,
        c,
        [2.0 * crown_r, 2.0 * crown_r, cz + crown_h],
        vec![
            Object {
                shape: Shape::Cylinder {
                    base: v3(base),
                    axis: Vec3::Z,
                    r: rng.gen_range(0.15..0.3),
                    len: (trunk_h + crown_h * 0.5) as f32,
                },
                mat: trunk,
            },
            Object {
                shape: Shape::Ellipsoid {
                    c: v3(c),
                    r: Vec3::new(crown_r as f32, crown_r as f32, crown_h as f32),
                },
                mat: leaves,
            },
        ],
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> FlightParams {
        FlightParams {
            frames: Some(3),
            ..FlightParams::default()
        }
        .scaled(160, 120)
    }

    #[test]
    fn default_geometry_is_the_papers() {
        let p = FlightParams::default();
        let dr = p.delta_r(50.0 * FOOT);
        assert!(
            (dr / FOOT - 6.0).abs() < 0.05,
            "Δr(50 ft) = {} ft",
            dr / FOOT
        );
        let s = p.clone().scaled(320, 240);
        assert!((s.bf() - p.bf()).abs() < 1e-9);
        assert!(p.frame_count() > 10);
    }

    #[test]
    fn deterministic_and_seed_dependent() {
        let a = Flight::new(small()).unwrap();
        let b = Flight::new(small()).unwrap();
        let (la, ra) = a.render(1);
        let (lb, rb) = b.render(1);
        assert_eq!(la, lb);
        assert_eq!(ra, rb);
        assert_ne!(la, ra);
        let c = Flight::new(FlightParams { seed: 9, ..small() }).unwrap();
        assert_ne!(c.render(1).0, la);
    }

    #[test]
    fn target_projects_to_centre_with_expected_disparity() {
        let p = FlightParams {
            noise: 0.0,
            ..small()
        };
        let f = Flight::new(p).unwrap();
        let t = f.truth(0).target.unwrap();
        // Collision course: the panel centre projects near the principal point.
        let u = (t.bbox[0] + t.bbox[2]) / 2.0;
        let v = (t.bbox[1] + t.bbox[3]) / 2.0;
        assert!((u - f.calib.cx).abs() < 1.0 && (v - f.calib.cy).abs() < 1.0);
        assert!((t.range - 60.0).abs() < 0.05);
        // The panel changes the pixels inside its box and nothing far outside; in the
        // right image the change moves left by the disparity f·b/Z.
        let (l, r) = f.render(0);
        let none = Flight::new(FlightParams {
            obstacle: ObstacleKind::None,
            noise: 0.0,
            ..small()
        })
        .unwrap();
        let (l0, r0) = none.render(0);
        let (ui, vi) = (u.round() as usize, v.round() as usize);
        assert_ne!(l.get(ui, vi), l0.get(ui, vi));
        assert_eq!(l.get(ui + 10, vi), l0.get(ui + 10, vi));
        let d = f.calib.bf() / t.centre_cam[2];
        let ur = (u - d).round() as usize;
        assert_ne!(r.get(ur, vi), r0.get(ur, vi));
        assert_eq!(r.get(ur + 10, vi), r0.get(ur + 10, vi));
    }

    #[test]
    fn rejects_bad_params() {
        let e = Flight::new(FlightParams {
            speed: -1.0,
            ..small()
        })
        .unwrap_err();
        assert!(e.to_string().contains("speed"), "{e}");
        let e = Flight::new(FlightParams {
            frames: Some(1000),
            ..small()
        })
        .unwrap_err();
        assert!(e.to_string().contains("frames"), "{e}");
    }
}
