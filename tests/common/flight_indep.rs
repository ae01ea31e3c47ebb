//! An independent stereo flight renderer for VISTA's acceptance suite.
//!
//! It shares no code and no modelling choice with `vigil::vista::sim` beyond the pinhole
//! camera and the file format it writes:
//! * **Primitives**: spheres, vertical capped cylinders and yawed boxes, ray-cast per pixel
//!   against every primitive whose projected bounding sphere covers the pixel (a z-buffer
//!   over primitives), the ground plane analytically, sky behind.
//! * **Textures**: blocky cell speckle (nearest-cell hashes, not interpolated noise), sums
//!   of random-direction gratings, bricks and windows, text bars on signs; each term fades
//!   out when its feature size falls under two pixel footprints.
//! * **Lighting**: sun anywhere in azimuth (front-lit or back-lit obstacles), 8–70°
//!   elevation, sky-dome ambient, cast shadows of every object on the ground.
//! * **Camera**: per-camera gain and offset, vignetting, a filmic tone curve, Gaussian optics
//!   blur, shot + read noise, 8-bit quantisation; the principal point off the image centre.
//! * **Scenes**: obstacles anywhere in the collision volume (lateral ±2.6 m, vertical ±2.6
//!   m around the flight line), signs on posts, ground-standing poles, masts, lattice
//!   towers, single trees and walls; 1–3 obstacles; sky, tree line or buildings behind;
//!   clutter beside the corridor; camera pitch and roll.
//!
//! A flight is written in vigil's sequence folder format: `calib.toml`, `left/`, `right/`
//! (file names and formats vary per flight), `poses.csv` (heading/pitch/roll, rotation
//! matrix or quaternion), and the generic `truth_obstacles.csv`.

#![allow(dead_code)]

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::path::{Path, PathBuf};

type Rng64 = rand_pcg::Pcg64;

/// Range (m) along the track to the primary obstacle at the first and last frame.
pub const START_RANGE: f64 = 40.0;
pub const END_RANGE: f64 = 8.0;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Tex {
    /// Uniform with a slight gradient.
    Plain,
    /// Nearest-cell random gray levels at `cell` metres, two scales.
    Speckle { cell: f64, contrast: f64 },
    /// Three random-direction gratings of wavelength `wl`.
    Grating { wl: f64, contrast: f64 },
    /// Bricks `w × h` metres with dark mortar.
    Brick { w: f64, h: f64 },
    /// Dark windows on a facade.
    Windows,
    /// Dark text bars on a panel.
    Text,
    /// Foliage: high-contrast small speckle.
    Leaves,
}

#[derive(Clone, Copy, Debug)]
struct Mat {
    albedo: f64,
    tex: Tex,
    seed: u64,
}

#[derive(Clone, Copy, Debug)]
enum Prim {
    Sphere {
        c: DVec3,
        r: f64,
    },
    /// Vertical cylinder from `base.z` up `h`, radius `r`.
    VCyl {
        base: DVec3,
        r: f64,
        h: f64,
    },
    /// Box centre `c`, half extents `e`, rotated by `yaw` about z.
    YBox {
        c: DVec3,
        e: DVec3,
        yaw: f64,
    },
}

impl Prim {
    fn bound(&self) -> (DVec3, f64) {
        match *self {
            Prim::Sphere { c, r } => (c, r),
            Prim::VCyl { base, r, h } => {
                (base + DVec3::Z * (h / 2.0), (r * r + h * h / 4.0).sqrt())
            }
            Prim::YBox { c, e, .. } => (c, e.length()),
        }
    }

    /// Nearest hit distance > 1e-4 along the unit ray, with the normal and the local
    /// surface coordinates (u, v) in metres for texturing.
    fn hit(&self, o: DVec3, d: DVec3) -> Option<(f64, DVec3, [f64; 2])> {
        match *self {
            Prim::Sphere { c, r } => {
                let oc = o - c;
                let b = oc.dot(d);
                let q = oc.dot(oc) - r * r;
                let disc = b * b - q;
                if disc < 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                let t = if -b - sq > 1e-4 { -b - sq } else { -b + sq };
                if t <= 1e-4 {
                    return None;
                }
                let p = o + d * t;
                let n = (p - c) / r;
                Some((t, n, [n.y.atan2(n.x) * r, n.z * r]))
            }
            Prim::VCyl { base, r, h } => {
                let mut best: Option<(f64, DVec3, [f64; 2])> = None;
                let (ox, oy) = (o.x - base.x, o.y - base.y);
                let a = d.x * d.x + d.y * d.y;
                if a > 1e-12 {
                    let b = ox * d.x + oy * d.y;
                    let q = ox * ox + oy * oy - r * r;
                    let disc = b * b - a * q;
                    if disc >= 0.0 {
                        let sq = disc.sqrt();
                        for t in [(-b - sq) / a, (-b + sq) / a] {
                            if t > 1e-4 {
                                let z = o.z + d.z * t - base.z;
                                if (0.0..=h).contains(&z) {
                                    let p = o + d * t;
                                    let n = DVec3::new(p.x - base.x, p.y - base.y, 0.0) / r;
                                    best = Some((t, n, [n.y.atan2(n.x) * r, z]));
                                    break;
                                }
                            }
                        }
                    }
                }
                // Top cap.
                if d.z.abs() > 1e-12 {
                    let t = (base.z + h - o.z) / d.z;
                    if t > 1e-4 && best.is_none_or(|b| t < b.0) {
                        let p = o + d * t;
                        let (dx, dy) = (p.x - base.x, p.y - base.y);
                        if dx * dx + dy * dy <= r * r {
                            best = Some((t, DVec3::Z, [dx, dy]));
                        }
                    }
                }
                best
            }
            Prim::YBox { c, e, yaw } => {
                let (s, co) = yaw.sin_cos();
                let to_l = |v: DVec3| DVec3::new(co * v.x + s * v.y, -s * v.x + co * v.y, v.z);
                let lo = to_l(o - c);
                let ld = to_l(d);
                let mut t0 = f64::NEG_INFINITY;
                let mut t1 = f64::INFINITY;
                let mut ax = 0;
                for i in 0..3 {
                    let (oi, di, ei) = (lo[i], ld[i], e[i]);
                    if di.abs() < 1e-12 {
                        if oi.abs() > ei {
                            return None;
                        }
                        continue;
                    }
                    let (mut a, mut b) = ((-ei - oi) / di, (ei - oi) / di);
                    if a > b {
                        std::mem::swap(&mut a, &mut b);
                    }
                    if a > t0 {
                        t0 = a;
                        ax = i;
                    }
                    t1 = t1.min(b);
                }
                if t0 > t1 || t0 <= 1e-4 {
                    return None;
                }
                let lp = lo + ld * t0;
                let mut ln = DVec3::ZERO;
                ln[ax] = lp[ax].signum();
                let n = DVec3::new(co * ln.x - s * ln.y, s * ln.x + co * ln.y, ln.z);
                let uv = match ax {
                    0 => [lp.y, lp.z],
                    1 => [lp.x, lp.z],
                    _ => [lp.x, lp.y],
                };
                Some((t0, n, uv))
            }
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Part {
    prim: Prim,
    mat: Mat,
}

fn hash(a: i64, b: i64, seed: u64) -> f64 {
    let mut h = (a as u64).wrapping_mul(0x9E37_79B1_85EB_CA87)
        ^ (b as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ seed.wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    (h >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

/// Fade of a texture term of feature size `s` seen at footprint `fp` (both metres).
fn fade(s: f64, fp: f64) -> f64 {
    ((s / fp - 1.5) / 2.0).clamp(0.0, 1.0)
}

fn texture(m: &Mat, uv: [f64; 2], fp: f64) -> f64 {
    let [u, v] = uv;
    let g = match m.tex {
        Tex::Plain => 1.0 + 0.03 * (u * 0.7 + v * 0.4).sin(),
        Tex::Speckle { cell, contrast } => {
            let a = hash((u / cell).floor() as i64, (v / cell).floor() as i64, m.seed);
            let c4 = cell * 4.0;
            let b = hash(
                (u / c4).floor() as i64,
                (v / c4).floor() as i64,
                m.seed ^ 77,
            );
            1.0 + contrast * (0.6 * a * fade(cell, fp) + 0.4 * b * fade(c4, fp))
        }
        Tex::Grating { wl, contrast } => {
            let mut acc = 0.0;
            for i in 0..3 {
                let th = (hash(i, 1, m.seed) + 1.0) * std::f64::consts::PI;
                let w = wl * (1.0 + 0.5 * hash(i, 2, m.seed));
                let ph = hash(i, 3, m.seed) * 10.0;
                acc += (std::f64::consts::TAU * (u * th.cos() + v * th.sin()) / w + ph).sin()
                    * fade(w / 2.0, fp);
            }
            1.0 + contrast * acc / 3.0
        }
        Tex::Brick { w, h } => {
            let row = (v / h).floor();
            let off = if row as i64 % 2 == 0 { 0.0 } else { w / 2.0 };
            let fu = ((u + off) / w).fract().abs();
            let fv = (v / h).fract().abs();
            let mortar = fu < 0.06 || fv < 0.1;
            let tone = 1.0 + 0.15 * hash(((u + off) / w).floor() as i64, row as i64, m.seed);
            let f = fade(h * 0.3, fp);
            if mortar {
                1.0 - 0.45 * f
            } else {
                1.0 + (tone - 1.0) * fade(h, fp)
            }
        }
        Tex::Windows => {
            let (fu, fv) = ((u / 3.0).fract().abs(), (v / 3.2).fract().abs());
            let win = fu > 0.3 && fu < 0.8 && fv > 0.3 && fv < 0.75;
            if win {
                1.0 - 0.6 * fade(1.2, fp)
            } else {
                1.0 + 0.05 * hash((u / 0.5) as i64, (v / 0.5) as i64, m.seed) * fade(0.5, fp)
            }
        }
        Tex::Text => {
            // Rows of dark bars of random length, 0.06 m high.
            let row = (v / 0.11).floor() as i64;
            let fv = (v / 0.11).fract().abs();
            let word = (u / 0.09).floor() as i64;
            let on = fv > 0.35 && row.rem_euclid(3) != 0 && hash(word, row, m.seed) > -0.2;
            if on && u.abs() < 0.4 && v.abs() < 0.3 {
                1.0 - 0.75 * fade(0.06, fp)
            } else {
                1.0
            }
        }
        Tex::Leaves => {
            let a = hash((u / 0.07).floor() as i64, (v / 0.07).floor() as i64, m.seed);
            let b = hash(
                (u / 0.35).floor() as i64,
                (v / 0.35).floor() as i64,
                m.seed ^ 5,
            );
            1.0 + 0.5 * a * fade(0.07, fp) + 0.35 * b * fade(0.35, fp)
        }
    };
    (m.albedo * g).max(0.0)
}

#[derive(Clone, Debug)]
struct Light {
    sun: DVec3,
    sun_k: f64,
    ambient: f64,
    sky_h: f64,
    sky_z: f64,
    cloud: f64,
    cloud_seed: u64,
}

/// What the flight contains (the primary obstacle's kind, or obstacle-free).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Sign,
    Pole,
    Mast,
    Tower,
    Tree,
    Wall,
    Free,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Sign => "sign",
            Kind::Pole => "pole",
            Kind::Mast => "mast",
            Kind::Tower => "tower",
            Kind::Tree => "tree",
            Kind::Wall => "wall",
            Kind::Free => "free",
        }
    }
    const OBSTACLES: [Kind; 6] = [
        Kind::Sign,
        Kind::Pole,
        Kind::Mast,
        Kind::Tower,
        Kind::Tree,
        Kind::Wall,
    ];
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Background {
    Sky,
    TreeLine,
    Buildings,
}

/// One flight of the suite.
#[derive(Clone, Debug)]
pub struct FlightSpec {
    pub name: String,
    pub seed: u64,
    pub kind: Kind,
    /// Held out of all tuning (see [`suite`]).
    pub held_out: bool,
    /// One of the fresh flights ([`fresh`]).
    pub fresh: bool,
    /// One of the untouched flights ([`untouched`]).
    pub untouched: bool,
    /// One of the sealed flights ([`sealed`]).
    pub sealed: bool,
    /// One of the second sealed set ([`sealed2`]).
    pub sealed2: bool,
    /// One of the third sealed set ([`sealed3`]).
    pub sealed3: bool,
}

impl FlightSpec {
    /// One of the sets added after [`suite`] ([`fresh`], [`untouched`], [`sealed`],
    /// [`sealed2`], [`sealed3`]): not in the acceptance run unless named.
    pub fn later(&self) -> bool {
        self.fresh || self.untouched || self.sealed || self.sealed2 || self.sealed3
    }
}

/// A truth obstacle as written (world frame).
#[derive(Clone, Debug)]
pub struct TruthBox {
    pub id: usize,
    pub kind: String,
    pub centre: DVec3,
    pub size: DVec3,
    pub yaw_deg: f64,
}

/// A rendered flight's scene.
pub struct Scene {
    pub spec: FlightSpec,
    parts: Vec<Part>,
    ground: Mat,
    ground2: Mat,
    light: Light,
    pub truth: Vec<TruthBox>,
    pub background: Background,
    pub width: usize,
    pub height: usize,
    pub f: f64,
    pub cx: f64,
    pub cy: f64,
    pub baseline: f64,
    pub altitude: f64,
    pub heading_deg: f64,
    pub speed: f64,
    pub fps: f64,
    pub frames: usize,
    /// Camera attitude per frame (pitch, roll in degrees).
    pub attitude: Vec<(f64, f64)>,
    /// Primary obstacle's flight-frame lateral offset and height relative to the flight
    /// line (m).
    pub offset: (f64, f64),
    pub obstacles: usize,
    cam: CamModel,
}

#[derive(Clone, Debug)]
struct CamModel {
    exposure: f64,
    gain: [f64; 2],
    offset: [f64; 2],
    vignette: f64,
    blur: f64,
    read: f64,
    shot: f64,
}

/// The suite: 36 obstacle flights (10 signs, 8 poles, 5 masts, 4 towers, 5 trees, 4 walls)
/// and 12 obstacle-free ones. Flights whose index is odd are the held-out half: they
/// were never used to choose a parameter (renderer or pipeline), but have been run to
/// confirm or reject changes chosen on the even half (README); [`fresh`] has flights
/// looked at far less (each look is listed in the README).
pub fn suite() -> Vec<FlightSpec> {
    flights(
        &[
            (Kind::Sign, 10),
            (Kind::Pole, 8),
            (Kind::Mast, 5),
            (Kind::Tower, 4),
            (Kind::Tree, 5),
            (Kind::Wall, 4),
            (Kind::Free, 12),
        ],
        0,
        (0x1DE9_0000, 7919),
        Set::Suite,
    )
}

/// Flights of the given kinds in order, named from index `first`, seeded `base + i·step`;
/// flights of [`fresh`] and [`untouched`] are all held out; of [`suite`], the odd ones.
fn flights(
    counts: &[(Kind, usize)],
    first: usize,
    (base, step): (u64, u64),
    set: Set,
) -> Vec<FlightSpec> {
    counts
        .iter()
        .flat_map(|&(k, n)| std::iter::repeat_n(k, n))
        .enumerate()
        .map(|(i, kind)| FlightSpec {
            name: format!("{:02}_{}", first + i, kind.name()),
            seed: base + i as u64 * step,
            kind,
            held_out: set != Set::Suite || i % 2 == 1,
            fresh: set == Set::Fresh,
            untouched: set == Set::Untouched,
            sealed: set == Set::Sealed,
            sealed2: set == Set::Sealed2,
            sealed3: set == Set::Sealed3,
        })
        .collect()
}

/// 26 more flights, indices 48–73 (6 signs, 4 poles, 3 masts, 2 towers, 3 trees, 2
/// walls, 6 obstacle-free), from other seeds, added when the odd half of [`suite`] had
/// been looked at for several choices (README, "Attention"). They are run to confirm a
/// change already chosen on the tuning half, never to choose between settings; every
/// look is listed in the README.
pub fn fresh() -> Vec<FlightSpec> {
    flights(
        &[
            (Kind::Sign, 6),
            (Kind::Pole, 4),
            (Kind::Mast, 3),
            (Kind::Tower, 2),
            (Kind::Tree, 3),
            (Kind::Wall, 2),
            (Kind::Free, 6),
        ],
        48,
        (0x0F2E_5400, 104_729),
        Set::Fresh,
    )
}

/// Which part of the flights a spec belongs to.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Set {
    Suite,
    Fresh,
    Untouched,
    Sealed,
    Sealed2,
    Sealed3,
}

/// The kinds and counts of [`untouched`], [`sealed`], [`sealed2`] and [`sealed3`].
const LATER_COUNTS: [(Kind, usize); 7] = [
    (Kind::Sign, 8),
    (Kind::Pole, 6),
    (Kind::Mast, 4),
    (Kind::Tower, 4),
    (Kind::Tree, 4),
    (Kind::Wall, 4),
    (Kind::Free, 6),
];

/// 36 more flights, indices 74–109 (8 signs, 6 poles, 4 masts, 4 towers, 4 trees, 4
/// walls, 6 obstacle-free), from other seeds, added in round 15 when [`fresh`] had been
/// looked at sixteen times; the renderer was not changed for them. They were run twice
/// in round 15, after that landing's settings were chosen; in round 16 their misses
/// were examined frame by frame, so from then on they are tuning data like [`fresh`],
/// and [`sealed`] stands for unseen flights.
pub fn untouched() -> Vec<FlightSpec> {
    flights(&LATER_COUNTS, 74, (0x5EA1_7700, 15_485_863), Set::Untouched)
}

/// 36 more flights, indices 110–145 (the same kinds and counts as [`untouched`]), from
/// other seeds, added in round 16 before any of them was rendered. In round 16 they were
/// run five times, after that landing's settings were chosen, and only their per-flight
/// scores were read. In round 17 their misses were examined frame by frame, so from then
/// on they are tuning data, and [`sealed2`] stands for unseen flights.
pub fn sealed() -> Vec<FlightSpec> {
    flights(&LATER_COUNTS, 110, (0x2B7D_4E00, 32_452_843), Set::Sealed)
}

/// 36 more flights, indices 146–181 (the same kinds and counts as [`untouched`]), from
/// other seeds, added in round 17 before any of them was rendered. They are run only
/// after every setting of a landing is chosen, never to choose one, and never examined
/// frame by frame; every run is listed in the README ("Round 17", "Round 18"). In round
/// 18 one of them (wall 172) was run once by mistake with a probe setting, so
/// [`sealed3`] was added.
pub fn sealed2() -> Vec<FlightSpec> {
    flights(&LATER_COUNTS, 146, (0x61C3_9A00, 49_979_687), Set::Sealed2)
}

/// 36 more flights, indices 182–217 (the same kinds and counts as [`untouched`]), from
/// other seeds, added in round 18 before any of them was rendered, under the rules of
/// [`sealed2`].
pub fn sealed3() -> Vec<FlightSpec> {
    flights(&LATER_COUNTS, 182, (0x3F5A_2C00, 67_867_967), Set::Sealed3)
}

/// [`suite`], [`fresh`], [`untouched`], [`sealed`], [`sealed2`] and [`sealed3`] in that
/// order: index `i` is flight `i` of one.
pub fn all_flights() -> Vec<FlightSpec> {
    let mut v = suite();
    v.extend(fresh());
    v.extend(untouched());
    v.extend(sealed());
    v.extend(sealed2());
    v.extend(sealed3());
    v
}

struct Build<'a> {
    rng: &'a mut Rng64,
    parts: Vec<Part>,
    truth: Vec<TruthBox>,
    fwd: DVec3,
    right: DVec3,
    /// Flight altitude (m).
    alt: f64,
}

impl Build<'_> {
    fn mat_in(&mut self, lo: f64, hi: f64, tex: Tex) -> Mat {
        let a = self.rng.gen_range(lo..hi);
        self.mat(a, tex)
    }
    fn mat(&mut self, albedo: f64, tex: Tex) -> Mat {
        Mat {
            albedo,
            tex,
            seed: self.rng.gen(),
        }
    }
    fn at(&self, s: f64, l: f64, z: f64) -> DVec3 {
        self.fwd * s + self.right * l + DVec3::Z * z
    }
    fn truth(&mut self, kind: &str, centre: DVec3, size: DVec3, yaw: f64) {
        let id = self.truth.iter().map(|t| t.id).max().unwrap_or(0) + 1;
        self.truth_box(id, kind, centre, size, yaw);
    }
    /// Another box of obstacle `id` (a sign's post, a pole's cross-arm).
    fn truth_box(&mut self, id: usize, kind: &str, centre: DVec3, size: DVec3, yaw: f64) {
        self.truth.push(TruthBox {
            id,
            kind: kind.into(),
            centre,
            size,
            yaw_deg: yaw.to_degrees(),
        });
    }
    fn yaw_across(&self) -> f64 {
        // Box local x along the camera's right axis.
        self.right.y.atan2(self.right.x)
    }

    /// An obstacle of `kind` whose hazardous part is at flight-frame (s, l) and height z.
    fn obstacle(&mut self, kind: Kind, s: f64, l: f64, z: f64) {
        let g = self.at(s, l, 0.0);
        let yaw = self.yaw_across() + self.rng.gen_range(-0.35..0.35);
        match kind {
            Kind::Sign => {
                let (w, h) = (self.rng.gen_range(0.8..1.6), self.rng.gen_range(0.55..1.1));
                let z = z.max(h / 2.0 + 1.2);
                let c = g + DVec3::Z * z;
                let alb = if self.rng.gen_bool(0.5) {
                    self.rng.gen_range(0.65..0.95)
                } else {
                    self.rng.gen_range(0.1..0.5)
                };
                let tex = if self.rng.gen_bool(0.5) {
                    Tex::Text
                } else {
                    Tex::Plain
                };
                let pm = self.mat(alb, tex);
                self.parts.push(Part {
                    prim: Prim::YBox {
                        c,
                        e: DVec3::new(w / 2.0, 0.02, h / 2.0),
                        yaw,
                    },
                    mat: pm,
                });
                let post_r = self.rng.gen_range(0.03..0.06);
                let postm = self.mat(
                    0.45,
                    Tex::Grating {
                        wl: 0.3,
                        contrast: 0.2,
                    },
                );
                let back = DVec3::new(-yaw.sin(), yaw.cos(), 0.0) * 0.06;
                let back = if back.dot(self.fwd) < 0.0 {
                    -back
                } else {
                    back
                };
                self.parts.push(Part {
                    prim: Prim::VCyl {
                        base: g + back,
                        r: post_r,
                        h: z + h / 2.0,
                    },
                    mat: postm,
                });
                self.truth("sign", c, DVec3::new(w, 0.04, h), yaw);
                // The post that holds the panel is part of the sign: a second box of the
                // same obstacle (a report on it is the sign; `vigil::vista::eval`).
                // `VIGIL_SUITE_NO_POST=1` leaves it out (the truth of rounds ≤ 12).
                let id = self.truth.last().unwrap().id;
                let ph = z + h / 2.0;
                if std::env::var_os("VIGIL_SUITE_NO_POST").is_none() {
                    self.truth_box(
                        id,
                        "sign",
                        g + back + DVec3::Z * (ph / 2.0),
                        DVec3::new(2.0 * post_r, 2.0 * post_r, ph),
                        0.0,
                    );
                }
            }
            Kind::Pole => {
                let r = self.rng.gen_range(0.12..0.22);
                let h = (z + self.rng.gen_range(1.0..5.0))
                    .max(4.0)
                    .max(self.alt - 2.0);
                let m = self.mat_in(
                    0.2,
                    0.5,
                    Tex::Grating {
                        wl: 0.25,
                        contrast: 0.35,
                    },
                );
                self.parts.push(Part {
                    prim: Prim::VCyl { base: g, r, h },
                    mat: m,
                });
                let mut arm = None;
                if self.rng.gen_bool(0.5) {
                    // Cross-arm.
                    let am = self.mat(
                        0.35,
                        Tex::Speckle {
                            cell: 0.05,
                            contrast: 0.3,
                        },
                    );
                    let (c, yaw) = (g + DVec3::Z * (h - 0.4), self.yaw_across());
                    self.parts.push(Part {
                        prim: Prim::YBox {
                            c,
                            e: DVec3::new(1.1, 0.06, 0.06),
                            yaw,
                        },
                        mat: am,
                    });
                    arm = Some((c, yaw));
                }
                self.truth(
                    "pole",
                    g + DVec3::Z * (h / 2.0),
                    DVec3::new(2.0 * r, 2.0 * r, h),
                    0.0,
                );
                // The cross-arm is part of the pole: a second box of the same obstacle (as
                // a sign's post; since round 16). `VIGIL_SUITE_NO_ARM=1` leaves it out.
                if let Some((c, yaw)) =
                    arm.filter(|_| std::env::var_os("VIGIL_SUITE_NO_ARM").is_none())
                {
                    let id = self.truth.last().unwrap().id;
                    self.truth_box(id, "pole", c, DVec3::new(2.2, 0.12, 0.12), yaw);
                }
            }
            Kind::Mast => {
                let r = self.rng.gen_range(0.06..0.12);
                let h = self.rng.gen_range(12.0..22.0);
                let m = self.mat(
                    0.55,
                    Tex::Grating {
                        wl: 0.4,
                        contrast: 0.45,
                    },
                );
                self.parts.push(Part {
                    prim: Prim::VCyl { base: g, r, h },
                    mat: m,
                });
                // Red/white bands as separate short cylinders over the mast.
                let bm = self.mat(0.25, Tex::Plain);
                let mut zb = 1.0;
                while zb < h - 1.0 {
                    self.parts.push(Part {
                        prim: Prim::VCyl {
                            base: g + DVec3::Z * zb,
                            r: r * 1.05,
                            h: 1.0,
                        },
                        mat: bm,
                    });
                    zb += 2.0;
                }
                self.truth(
                    "mast",
                    g + DVec3::Z * (h / 2.0),
                    DVec3::new(2.0 * r, 2.0 * r, h),
                    0.0,
                );
            }
            Kind::Tower => {
                let wdt = self.rng.gen_range(1.2..2.0);
                let h = self.rng.gen_range(9.0..16.0);
                let m = self.mat(
                    0.4,
                    Tex::Speckle {
                        cell: 0.04,
                        contrast: 0.3,
                    },
                );
                let yaw = self.rng.gen_range(0.0..1.5);
                let (sy, cy) = f64::sin_cos(yaw);
                let ex = DVec3::new(cy, sy, 0.0) * (wdt / 2.0);
                let ey = DVec3::new(-sy, cy, 0.0) * (wdt / 2.0);
                for (a, b) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                    self.parts.push(Part {
                        prim: Prim::VCyl {
                            base: g + ex * a + ey * b,
                            r: 0.06,
                            h,
                        },
                        mat: m,
                    });
                }
                let mut zb = 1.5;
                while zb < h {
                    for e in [ex, -ex, ey, -ey] {
                        let c = g + e + DVec3::Z * zb;
                        let along = if e.dot(ex).abs() > 1e-9 {
                            yaw + std::f64::consts::FRAC_PI_2
                        } else {
                            yaw
                        };
                        self.parts.push(Part {
                            prim: Prim::YBox {
                                c,
                                e: DVec3::new(wdt / 2.0, 0.04, 0.04),
                                yaw: along,
                            },
                            mat: m,
                        });
                    }
                    zb += self.rng.gen_range(1.2..2.0);
                }
                self.truth(
                    "tower",
                    g + DVec3::Z * (h / 2.0),
                    DVec3::new(wdt + 0.12, wdt + 0.12, h),
                    yaw,
                );
            }
            Kind::Tree => {
                let crown_r = self.rng.gen_range(1.3..2.4);
                let cz = z.max(crown_r + 1.5);
                self.tree_at(g, cz, crown_r);
                let top = cz + crown_r * 1.1;
                self.truth(
                    "tree",
                    g + DVec3::Z * (top / 2.0),
                    DVec3::new(2.6 * crown_r, 2.6 * crown_r, top),
                    0.0,
                );
            }
            Kind::Wall => {
                let w = self.rng.gen_range(5.0..11.0);
                let h = (z + self.rng.gen_range(0.5..2.5))
                    .max(2.5)
                    .max(self.alt - 2.0);
                let (bw, bh) = (self.rng.gen_range(0.2..0.4), self.rng.gen_range(0.06..0.12));
                let m = self.mat_in(0.3, 0.6, Tex::Brick { w: bw, h: bh });
                let c = g + DVec3::Z * (h / 2.0);
                self.parts.push(Part {
                    prim: Prim::YBox {
                        c,
                        e: DVec3::new(w / 2.0, 0.15, h / 2.0),
                        yaw,
                    },
                    mat: m,
                });
                self.truth("wall", c, DVec3::new(w, 0.3, h), yaw);
            }
            Kind::Free => {}
        }
    }

    /// A tree: a trunk and 4–7 crown spheres around height `cz`.
    fn tree_at(&mut self, g: DVec3, cz: f64, crown_r: f64) {
        let tm = self.mat(
            0.22,
            Tex::Grating {
                wl: 0.15,
                contrast: 0.4,
            },
        );
        self.parts.push(Part {
            prim: Prim::VCyl {
                base: g,
                r: 0.12 + 0.05 * crown_r,
                h: cz,
            },
            mat: tm,
        });
        let lm = self.mat_in(0.15, 0.32, Tex::Leaves);
        let n = self.rng.gen_range(4..8);
        for _ in 0..n {
            let d = DVec3::new(
                self.rng.gen_range(-0.6..0.6),
                self.rng.gen_range(-0.6..0.6),
                self.rng.gen_range(-0.5..0.6),
            ) * crown_r;
            self.parts.push(Part {
                prim: Prim::Sphere {
                    c: g + DVec3::Z * cz + d,
                    r: crown_r * self.rng.gen_range(0.45..0.7),
                },
                mat: lm,
            });
        }
    }
}

impl Scene {
    /// Builds the scene of a flight (deterministic in its seed).
    pub fn new(spec: &FlightSpec) -> Scene {
        let mut rng = Rng64::seed_from_u64(spec.seed);
        let width = 640;
        let height = 480;
        let f = rng.gen_range(700.0..950.0);
        let baseline = rng.gen_range(0.2..0.36);
        let cx = (width as f64 - 1.0) / 2.0 + rng.gen_range(-6.0..6.0);
        let cy = (height as f64 - 1.0) / 2.0 + rng.gen_range(-6.0..6.0);
        let altitude = rng.gen_range(4.0..7.0);
        let heading_deg: f64 = rng.gen_range(0.0..360.0);
        let speed = rng.gen_range(3.0..8.0);
        // Obstacle-free flights take shorter steps (more frames for the false-alarm count).
        let step = if spec.kind == Kind::Free {
            rng.gen_range(1.4..1.9)
        } else {
            rng.gen_range(1.6..3.2)
        };
        let fps = speed / step;
        let frames = ((START_RANGE - END_RANGE) / step).floor() as usize + 1;
        let psi = heading_deg.to_radians();
        let fwd = DVec3::new(psi.sin(), psi.cos(), 0.0);
        let right = DVec3::new(psi.cos(), -psi.sin(), 0.0);
        let pitch0 = rng.gen_range(-5.0..3.0);
        let roll0 = rng.gen_range(-8.0..8.0);
        let attitude = (0..frames)
            .map(|_| {
                (
                    pitch0 + rng.gen_range(-0.7..0.7),
                    roll0 + rng.gen_range(-1.0..1.0),
                )
            })
            .collect();
        let sun_az = rng.gen_range(0.0..std::f64::consts::TAU);
        let sun_el: f64 = rng.gen_range(8f64..70.0).to_radians();
        let bright = rng.gen_range(0.6..1.3);
        let light = Light {
            sun: DVec3::new(
                sun_az.sin() * sun_el.cos(),
                sun_az.cos() * sun_el.cos(),
                sun_el.sin(),
            ),
            sun_k: rng.gen_range(0.4..0.9) * bright,
            ambient: rng.gen_range(0.2..0.5) * bright,
            sky_h: rng.gen_range(0.75..1.0) * bright,
            sky_z: rng.gen_range(0.45..0.8) * bright,
            cloud: rng.gen_range(0.0..0.2),
            cloud_seed: rng.gen(),
        };
        let gtex = if rng.gen_bool(0.5) {
            Tex::Speckle {
                cell: rng.gen_range(0.04..0.12),
                contrast: rng.gen_range(0.3..0.6),
            }
        } else {
            Tex::Grating {
                wl: rng.gen_range(0.1..0.4),
                contrast: rng.gen_range(0.3..0.6),
            }
        };
        let ground = Mat {
            albedo: rng.gen_range(0.2..0.4),
            tex: gtex,
            seed: rng.gen(),
        };
        let ground2 = Mat {
            albedo: rng.gen_range(0.8..1.2),
            tex: Tex::Speckle {
                cell: rng.gen_range(1.0..3.0),
                contrast: 0.3,
            },
            seed: rng.gen(),
        };
        let background = match rng.gen_range(0..3) {
            0 => Background::Sky,
            1 => Background::TreeLine,
            _ => Background::Buildings,
        };
        let cam = CamModel {
            exposure: rng.gen_range(0.8..1.3),
            gain: [1.0, 1.0 + rng.gen_range(-0.07..0.07)],
            offset: [rng.gen_range(-3.0..3.0), rng.gen_range(-3.0..3.0)],
            vignette: rng.gen_range(0.05..0.35),
            blur: rng.gen_range(0.35..0.8),
            read: rng.gen_range(0.5..2.5),
            shot: rng.gen_range(0.02..0.1),
        };
        let mut b = Build {
            rng: &mut rng,
            parts: Vec::new(),
            truth: Vec::new(),
            fwd,
            right,
            alt: altitude,
        };
        // Primary obstacle at s = 0; the flight starts 40 m before it.
        let mut offset = (0.0, 0.0);
        let mut obstacles = 0;
        if spec.kind != Kind::Free {
            let l = b.rng.gen_range(-2.6..2.6);
            let dh = b.rng.gen_range(-2.6..2.6);
            offset = (l, dh);
            b.obstacle(spec.kind, 0.0, l, altitude + dh);
            obstacles = 1;
            // 0–2 more, behind the primary (in the volume) or beside the corridor.
            let extra = b.rng.gen_range(0..3);
            let mut used_l = vec![l];
            for _ in 0..extra {
                let k = Kind::OBSTACLES[b.rng.gen_range(0..6)];
                let inside = b.rng.gen_bool(0.5);
                let (s, l2) = if inside {
                    let mut l2 = b.rng.gen_range(-2.6..2.6);
                    for _ in 0..20 {
                        if used_l.iter().all(|u: &f64| (u - l2).abs() > 2.0) {
                            break;
                        }
                        l2 = b.rng.gen_range(-2.6..2.6);
                    }
                    (b.rng.gen_range(6.0..30.0), l2)
                } else {
                    // Beside the corridor: nothing reaches within 4 m of the flight line.
                    let side = if b.rng.gen_bool(0.5) { 1.0 } else { -1.0 };
                    (
                        b.rng.gen_range(-20.0..30.0),
                        side * b.rng.gen_range(10.0..14.0),
                    )
                };
                used_l.push(l2);
                let dh2 = b.rng.gen_range(-2.6..2.6);
                b.obstacle(k, s, l2, altitude + dh2);
                obstacles += 1;
            }
        } else {
            // Obstacle-free: tall things beside the corridor only.
            for _ in 0..b.rng.gen_range(1..4) {
                let k = Kind::OBSTACLES[b.rng.gen_range(0..6)];
                let side = if b.rng.gen_bool(0.5) { 1.0 } else { -1.0 };
                let s = b.rng.gen_range(-20.0..40.0);
                let l = side * b.rng.gen_range(10.0..14.0);
                b.obstacle(k, s, l, altitude);
            }
        }
        // Clutter beside the corridor: rocks, bushes, crates (≥ 6 m off the flight line).
        for _ in 0..b.rng.gen_range(8..20) {
            let s = b.rng.gen_range(-35.0..60.0);
            let side = if b.rng.gen_bool(0.5) { 1.0 } else { -1.0 };
            let l = side * b.rng.gen_range(7.0..25.0);
            let g = b.at(s, l, 0.0);
            match b.rng.gen_range(0..3) {
                0 => {
                    let r = b.rng.gen_range(0.3..1.0);
                    let m = b.mat_in(
                        0.3,
                        0.6,
                        Tex::Speckle {
                            cell: 0.05,
                            contrast: 0.4,
                        },
                    );
                    b.parts.push(Part {
                        prim: Prim::Sphere {
                            c: g + DVec3::Z * (r * 0.5),
                            r,
                        },
                        mat: m,
                    });
                }
                1 => {
                    let r = b.rng.gen_range(0.5..1.2);
                    let m = b.mat(0.25, Tex::Leaves);
                    b.parts.push(Part {
                        prim: Prim::Sphere {
                            c: g + DVec3::Z * r,
                            r,
                        },
                        mat: m,
                    });
                }
                _ => {
                    let e = b.rng.gen_range(0.3..1.0);
                    let m = b.mat_in(
                        0.3,
                        0.7,
                        Tex::Grating {
                            wl: 0.2,
                            contrast: 0.3,
                        },
                    );
                    let yaw = b.rng.gen_range(0.0..3.0);
                    b.parts.push(Part {
                        prim: Prim::YBox {
                            c: g + DVec3::Z * e,
                            e: DVec3::splat(e),
                            yaw,
                        },
                        mat: m,
                    });
                }
            }
        }
        // Background, beyond the collision volume for the whole flight (≥ 70 m past the
        // last camera position).
        match background {
            Background::Sky => {}
            Background::TreeLine => {
                let s0 = b.rng.gen_range(70.0..140.0);
                let mut l = -120.0;
                while l < 120.0 {
                    let s = s0 + b.rng.gen_range(0.0..20.0) - END_RANGE;
                    let g = b.at(s + END_RANGE, l, 0.0);
                    let cr = b.rng.gen_range(3.0..6.0);
                    let cz = cr + b.rng.gen_range(2.0..6.0);
                    b.tree_at(g, cz, cr);
                    l += b.rng.gen_range(5.0..10.0);
                }
            }
            Background::Buildings => {
                let mut l = -150.0;
                while l < 150.0 {
                    let s = b.rng.gen_range(75.0..160.0);
                    let (w, d, h) = (
                        b.rng.gen_range(8.0..25.0),
                        b.rng.gen_range(8.0..20.0),
                        b.rng.gen_range(6.0..25.0),
                    );
                    let m = b.mat_in(0.3, 0.75, Tex::Windows);
                    let yaw = b.yaw_across();
                    b.parts.push(Part {
                        prim: Prim::YBox {
                            c: b.at(s, l, h / 2.0),
                            e: DVec3::new(w / 2.0, d / 2.0, h / 2.0),
                            yaw,
                        },
                        mat: m,
                    });
                    l += w + b.rng.gen_range(2.0..15.0);
                }
            }
        }
        let parts = std::mem::take(&mut b.parts);
        let truth = std::mem::take(&mut b.truth);
        Scene {
            spec: spec.clone(),
            parts,
            ground,
            ground2,
            light,
            truth,
            background,
            width,
            height,
            f,
            cx,
            cy,
            baseline,
            altitude,
            heading_deg,
            speed,
            fps,
            frames,
            attitude,
            offset,
            obstacles,
            cam,
        }
    }

    /// Left camera centre at frame `k` (the primary obstacle's ground point is the origin).
    pub fn position(&self, k: usize) -> DVec3 {
        let psi = self.heading_deg.to_radians();
        let fwd = DVec3::new(psi.sin(), psi.cos(), 0.0);
        let s = -START_RANGE + self.speed / self.fps * k as f64;
        fwd * s + DVec3::Z * self.altitude
    }

    /// Camera axes (right, down, forward) in the world frame at frame `k`: yaw to the
    /// heading, pitch nose-up positive about the right axis, roll right-wing-down positive
    /// about the forward axis (the convention the README documents).
    pub fn axes(&self, k: usize) -> (DVec3, DVec3, DVec3) {
        let (pitch, roll) = self.attitude[k];
        let psi = self.heading_deg.to_radians();
        let (th, ph) = (pitch.to_radians(), roll.to_radians());
        let f0 = DVec3::new(psi.sin(), psi.cos(), 0.0);
        let r0 = DVec3::new(psi.cos(), -psi.sin(), 0.0);
        // Pitch about r0: forward tilts up.
        let fwd = f0 * th.cos() + DVec3::Z * th.sin();
        let up = DVec3::Z * th.cos() - f0 * th.sin();
        let down0 = -up;
        // Roll about fwd: right axis tilts down for positive roll.
        let right = r0 * ph.cos() + down0 * ph.sin();
        let down = down0 * ph.cos() - r0 * ph.sin();
        (right, down, fwd)
    }

    fn sky(&self, d: DVec3) -> f64 {
        let l = &self.light;
        let el = d.z.clamp(-1.0, 1.0);
        let mut g = if el > 0.0 {
            l.sky_h + (l.sky_z - l.sky_h) * el.sqrt()
        } else {
            l.sky_h * 0.9
        };
        let glow = d.dot(l.sun).max(0.0).powi(16) * 0.3;
        g += glow;
        if el > 0.02 && l.cloud > 0.0 {
            // Clouds on a plane 800 m up, blocky cells blurred by products of sines.
            let t = 800.0 / el;
            let (u, v) = (d.x * t, d.y * t);
            let c = ((u / 230.0).sin() * (v / 170.0 + 1.3).sin()
                + 0.5 * (u / 61.0 + v / 83.0).sin() * (v / 47.0).cos())
            .max(0.0);
            g += l.cloud * c * (1.0 - el);
        }
        g
    }

    fn shadowed(&self, p: DVec3, casters: &[usize]) -> bool {
        let s = self.light.sun;
        for &pi in casters {
            let part = &self.parts[pi];
            let (c, r) = part.prim.bound();
            let oc = p - c;
            let b = oc.dot(s);
            if oc.dot(oc) - b * b > r * r || b > r {
                continue;
            }
            if part.prim.hit(p + s * 1e-3, s).is_some() {
                return true;
            }
        }
        false
    }

    fn shade(&self, alb: f64, n: DVec3, lit: bool) -> f64 {
        let l = &self.light;
        let sun = if lit {
            n.dot(l.sun).max(0.0) * l.sun_k
        } else {
            0.0
        };
        let sky = l.ambient * (0.6 + 0.4 * n.z.max(-1.0));
        alb * (sun + sky)
    }

    /// Linear radiance of one view (0 = left, 1 = right) of frame `k`.
    fn radiance(&self, k: usize, cam: usize) -> Vec<f64> {
        let (r, d, fw) = self.axes(k);
        let o = self.position(k) + r * (self.baseline * cam as f64);
        let (w, h) = (self.width, self.height);
        let mut img = vec![0.0; w * h];
        let mut depth = vec![f64::INFINITY; w * h];
        let mut normal = vec![DVec3::ZERO; w * h];
        let mut alb = vec![0.0; w * h];
        // Shadow casters: parts within 150 m of the camera (shadows are tested to 120 m).
        let casters: Vec<usize> = (0..self.parts.len())
            .filter(|&i| (self.parts[i].prim.bound().0 - o).length() < 150.0)
            .collect();
        let ray = |u: f64, v: f64| {
            (r * ((u - self.cx) / self.f) + d * ((v - self.cy) / self.f) + fw).normalize()
        };
        // Objects, each over the screen rectangle of its bounding sphere.
        for part in &self.parts {
            let (c, rad) = part.prim.bound();
            let pc = c - o;
            let (x, y, z) = (pc.dot(r), pc.dot(d), pc.dot(fw));
            if z + rad < 0.1 {
                continue;
            }
            let (u0, u1, v0, v1) = if z - rad > 0.1 {
                // Every point of the sphere has X in x ± rad and Z in z ± rad (Z > 0).
                let (za, zb) = (z - rad, z + rad);
                let lo = |a: f64| (a / za).min(a / zb);
                let hi = |a: f64| (a / za).max(a / zb);
                (
                    self.cx + self.f * lo(x - rad) - 1.0,
                    self.cx + self.f * hi(x + rad) + 1.0,
                    self.cy + self.f * lo(y - rad) - 1.0,
                    self.cy + self.f * hi(y + rad) + 1.0,
                )
            } else {
                (0.0, w as f64, 0.0, h as f64)
            };
            let ua = u0.floor().max(0.0) as usize;
            let ub = (u1.ceil().max(0.0) as usize).min(w);
            let va = v0.floor().max(0.0) as usize;
            let vb = (v1.ceil().max(0.0) as usize).min(h);
            for v in va..vb {
                for u in ua..ub {
                    let dir = ray(u as f64, v as f64);
                    let i = v * w + u;
                    if let Some((t, n, uv)) = part.prim.hit(o, dir) {
                        if t < depth[i] {
                            depth[i] = t;
                            let fp =
                                t / self.f / dir.dot(fw).max(0.2) / n.dot(-dir).abs().max(0.15);
                            normal[i] = if n.dot(dir) > 0.0 { -n } else { n };
                            alb[i] = texture(&part.mat, uv, fp);
                        }
                    }
                }
            }
        }
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let dir = ray(u as f64, v as f64);
                // Ground.
                let tg = if dir.z < -1e-9 {
                    -o.z / dir.z
                } else {
                    f64::INFINITY
                };
                let g = if tg < depth[i] {
                    let p = o + dir * tg;
                    let fp = tg / self.f / dir.dot(fw).max(0.2) / (-dir.z).max(0.02);
                    let a = texture(&self.ground, [p.x, p.y], fp)
                        * texture(&self.ground2, [p.x, p.y], fp);
                    let lit = tg > 120.0 || !self.shadowed(p, &casters);
                    let val = self.shade(a, DVec3::Z, lit);
                    // Aerial perspective.
                    let hz = (-tg / 900.0).exp();
                    val * hz + self.light.sky_h * 0.9 * (1.0 - hz)
                } else if depth[i].is_finite() {
                    let val = self.shade(alb[i], normal[i], true);
                    let hz = (-depth[i] / 900.0).exp();
                    val * hz + self.light.sky_h * 0.9 * (1.0 - hz)
                } else {
                    self.sky(dir)
                };
                img[i] = g;
            }
        }
        img
    }

    /// The 8-bit image of one view: tone curve, gain, vignetting, blur, noise.
    pub fn render(&self, k: usize, cam: usize) -> Vec<u8> {
        let rad = self.radiance(k, cam);
        let (w, h) = (self.width, self.height);
        let cm = &self.cam;
        let rmax = ((w * w + h * h) as f64).sqrt() / 2.0;
        let mut lin: Vec<f64> = rad
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                let (u, v) = ((i % w) as f64 - self.cx, (i / w) as f64 - self.cy);
                let rr = (u * u + v * v).sqrt() / rmax;
                let vig = 1.0 - cm.vignette * rr * rr;
                x * vig * cm.exposure * cm.gain[cam]
            })
            .collect();
        // Separable Gaussian blur.
        let s = cm.blur;
        let kr = 2i64;
        let kw: Vec<f64> = (-kr..=kr)
            .map(|i| (-(i * i) as f64 / (2.0 * s * s)).exp())
            .collect();
        let ks: f64 = kw.iter().sum();
        let mut tmp = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut a = 0.0;
                for (j, kv) in kw.iter().enumerate() {
                    let xx = (x as i64 + j as i64 - kr).clamp(0, w as i64 - 1) as usize;
                    a += kv * lin[y * w + xx];
                }
                tmp[y * w + x] = a / ks;
            }
        }
        for y in 0..h {
            for x in 0..w {
                let mut a = 0.0;
                for (j, kv) in kw.iter().enumerate() {
                    let yy = (y as i64 + j as i64 - kr).clamp(0, h as i64 - 1) as usize;
                    a += kv * tmp[yy * w + x];
                }
                lin[y * w + x] = a / ks;
            }
        }
        let mut rng =
            Rng64::seed_from_u64(self.spec.seed ^ ((k as u64) << 8) ^ cam as u64 ^ 0xABCD);
        let unit = Normal::new(0.0, 1.0).expect("unit normal");
        lin.iter()
            .map(|&x| {
                // Filmic tone curve to 0..255.
                let y = 255.0 * (1.0 - (-1.6 * x.max(0.0)).exp()) / (1.0 - (-1.6f64).exp());
                let sigma = (cm.read * cm.read + cm.shot * y.max(0.0)).sqrt();
                let n: f64 = unit.sample(&mut rng);
                (y + cm.offset[cam] + sigma * n).round().clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    /// The truth as vigil's generic truth rows.
    pub fn truth_csv(&self) -> String {
        let mut s = String::from("# independent renderer; static obstacles\nframe,id,kind,x,y,z,size_x,size_y,size_z,yaw_deg\n");
        for t in &self.truth {
            s.push_str(&format!(
                "*,{},{},{},{},{},{},{},{},{}\n",
                t.id,
                t.kind,
                t.centre.x,
                t.centre.y,
                t.centre.z,
                t.size.x,
                t.size.y,
                t.size.z,
                t.yaw_deg
            ));
        }
        s
    }
}

/// Rotation matrix → quaternion (w, x, y, z), Shepperd's method.
fn quat(m: [[f64; 3]; 3]) -> [f64; 4] {
    let tr = m[0][0] + m[1][1] + m[2][2];
    if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][2] - m[2][0]) / s,
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[1][0] - m[0][1]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
        ]
    }
}

fn save_gray(path: &Path, w: usize, h: usize, data: &[u8]) {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("png");
    if ext == "pgm" {
        let mut out = format!("P5\n{w} {h}\n255\n").into_bytes();
        out.extend_from_slice(data);
        std::fs::write(path, out).expect("write pgm");
    } else {
        image::GrayImage::from_raw(w as u32, h as u32, data.to_vec())
            .expect("buffer size")
            .save(path)
            .expect("write png");
    }
}

/// What [`write_flight`] wrote.
#[derive(Clone, Debug)]
pub struct Written {
    pub dir: PathBuf,
    pub frames: usize,
    /// Pose convention used: `hpr`, `matrix` or `quaternion`.
    pub poses: &'static str,
    pub render_s: f64,
}

/// Renders `scene` into `dir` in vigil's sequence folder format (all frames unless `max`).
pub fn write_flight(scene: &Scene, dir: &Path, max: Option<usize>) -> Written {
    let t0 = std::time::Instant::now();
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir.join("left")).expect("create left/");
    std::fs::create_dir_all(dir.join("right")).expect("create right/");
    let mut rng = Rng64::seed_from_u64(scene.spec.seed ^ 0x5EED);
    let n = max.map_or(scene.frames, |m| m.min(scene.frames));
    // File naming: vigil's 6 digits, or a prefix with unpadded numbers from 1, as .png or .pgm.
    let scheme = rng.gen_range(0..3);
    let name = |side: &str, k: usize| match scheme {
        0 => format!("{k:06}.png"),
        1 => format!(
            "{}_{}.png",
            if side == "left" { "cam0" } else { "cam1" },
            k + 1
        ),
        _ => format!("frame-{}.pgm", k + 1),
    };
    for k in 0..n {
        for (cam, side) in ["left", "right"].iter().enumerate() {
            let img = scene.render(k, cam);
            save_gray(
                &dir.join(side).join(name(side, k)),
                scene.width,
                scene.height,
                &img,
            );
        }
    }
    // Calibration, written by hand in the stereo TOML format.
    let calib = format!(
        "# independent renderer\nimage_size = [{w}, {h}]\n\n[left]\nfx = {f}\nfy = {f}\ncx = {cx}\ncy = {cy}\ndist = [0.0, 0.0, 0.0, 0.0, 0.0]\n\n[right]\nfx = {f}\nfy = {f}\ncx = {cx}\ncy = {cy}\ndist = [0.0, 0.0, 0.0, 0.0, 0.0]\n\n[stereo]\nR = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\nT = [{tx}, 0.0, 0.0]\n",
        w = scene.width,
        h = scene.height,
        f = scene.f,
        cx = scene.cx,
        cy = scene.cy,
        tx = -scene.baseline
    );
    std::fs::write(dir.join("calib.toml"), calib).expect("write calib");
    let conv = ["hpr", "matrix", "quaternion"][rng.gen_range(0..3)];
    let mut poses = match conv {
        "hpr" => "t,x,y,z,heading_deg,pitch_deg,roll_deg\n".to_string(),
        "matrix" => "frame,t,x,y,z,r11,r12,r13,r21,r22,r23,r31,r32,r33\n".to_string(),
        _ => "frame,t,x,y,z,qw,qx,qy,qz\n".to_string(),
    };
    for k in 0..n {
        let p = scene.position(k);
        let t = k as f64 / scene.fps;
        let (r, d, f) = scene.axes(k);
        let m = [[r.x, d.x, f.x], [r.y, d.y, f.y], [r.z, d.z, f.z]];
        match conv {
            "hpr" => {
                let (pitch, roll) = scene.attitude[k];
                poses.push_str(&format!(
                    "{t},{},{},{},{},{pitch},{roll}\n",
                    p.x, p.y, p.z, scene.heading_deg
                ));
            }
            "matrix" => {
                poses.push_str(&format!("{k},{t},{},{},{}", p.x, p.y, p.z));
                for row in m {
                    for v in row {
                        poses.push_str(&format!(",{v}"));
                    }
                }
                poses.push('\n');
            }
            _ => {
                let q = quat(m);
                // Quaternions need not be unit length in the file (vigil normalises).
                let s = rng.gen_range(0.5..2.0);
                poses.push_str(&format!(
                    "{k},{t},{},{},{},{},{},{},{}\n",
                    p.x,
                    p.y,
                    p.z,
                    q[0] * s,
                    q[1] * s,
                    q[2] * s,
                    q[3] * s
                ));
            }
        }
    }
    std::fs::write(dir.join("poses.csv"), poses).expect("write poses");
    std::fs::write(dir.join("truth_obstacles.csv"), scene.truth_csv()).expect("write truth");
    Written {
        dir: dir.to_path_buf(),
        frames: n,
        poses: conv,
        render_s: t0.elapsed().as_secs_f64(),
    }
}

/// As [`write_flight`], but a folder that already holds a complete rendering of the same
/// flight (its `rendered.txt` names the seed and frame count) is reused as it is
/// (`render_s` = 0): for reruns of the suite with `VIGIL_SUITE_CACHE`.
pub fn write_flight_cached(scene: &Scene, dir: &Path, max: Option<usize>) -> Written {
    let n = max.map_or(scene.frames, |m| m.min(scene.frames));
    let stamp = dir.join("rendered.txt");
    if let Ok(s) = std::fs::read_to_string(&stamp) {
        let mut it = s.split_whitespace();
        let seed = it.next().and_then(|v| v.parse::<u64>().ok());
        let frames = it.next().and_then(|v| v.parse::<usize>().ok());
        let conv = it.next();
        if seed == Some(scene.spec.seed) && frames == Some(n) {
            if let Some(conv) = ["hpr", "matrix", "quaternion"]
                .into_iter()
                .find(|c| Some(*c) == conv)
            {
                // The images are what the cache saves; the truth (cheap) is rewritten, so
                // a change to it, or `VIGIL_SUITE_NO_POST`, takes effect.
                std::fs::write(dir.join("truth_obstacles.csv"), scene.truth_csv())
                    .expect("write truth");
                return Written {
                    dir: dir.to_path_buf(),
                    frames: n,
                    poses: conv,
                    render_s: 0.0,
                };
            }
        }
    }
    let w = write_flight(scene, dir, max);
    std::fs::write(
        &stamp,
        format!("{} {} {}\n", scene.spec.seed, w.frames, w.poses),
    )
    .expect("write rendered.txt");
    w
}
