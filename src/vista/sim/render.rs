//! CPU ray casting of simple primitives with procedural textures: the renderer behind the
//! stereo flight simulator.
//!
//! The scene is a textured ground plane `z = 0`, a sky dome (brightness by elevation plus
//! faint clouds) and a list of objects (oriented boxes, finite cylinders, ellipsoids). Each
//! view is rendered in two passes: ground + sky analytically for every pixel, then every
//! object over the screen rectangle its bounding box projects to, with a depth buffer. The
//! ground texture is band-limited by the pixel footprint (octaves finer than two
//! footprints fade out), so the far field does not alias differently in the two views.
//!
//! World frame: x east, y north, z up (metres). Camera frame: x right, y down, z forward.
//! Pixel centres at integer coordinates (`u = f·X/Z + c_x`).

use glam::Vec3;

/// Surface appearance: `albedo · (1 + contrast · n(p / scale))` where `n` is value noise in
/// `[-1, 1]` with two octaves, then Lambert shading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Mean reflectance, in [0, 1].
    pub albedo: f32,
    /// Texture contrast: relative albedo swing, in [0, 1].
    pub contrast: f32,
    /// Texture feature size (m).
    pub scale: f32,
    /// Seed of the texture noise.
    pub seed: u32,
}

/// Geometric primitive (world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Box with centre `c`, half extents `h` in its own frame, rotated by `yaw` (radians,
    /// counter-clockwise about +z).
    Box {
        /// Centre (world frame, m).
        c: Vec3,
        /// Half extents along the box's own axes (m).
        h: Vec3,
        /// Rotation about +z (rad, CCW).
        yaw: f32,
    },
    /// Finite capped cylinder from `base` along the unit `axis` for `len`, radius `r`.
    Cylinder {
        /// Centre of the base cap (world frame, m).
        base: Vec3,
        /// Unit direction from the base to the top.
        axis: Vec3,
        /// Radius (m).
        r: f32,
        /// Length along `axis` (m).
        len: f32,
    },
    /// Axis-aligned ellipsoid with centre `c` and radii `r`.
    Ellipsoid {
        /// Centre (world frame, m).
        c: Vec3,
        /// Radii along x, y, z (m).
        r: Vec3,
    },
}

impl Shape {
    /// World axis-aligned bounding box (min, max).
    pub(crate) fn aabb(&self) -> (Vec3, Vec3) {
        match *self {
            Shape::Box { c, h, yaw } => {
                let (s, co) = yaw.sin_cos();
                let ex = (co * h.x).abs() + (s * h.y).abs();
                let ey = (s * h.x).abs() + (co * h.y).abs();
                let e = Vec3::new(ex, ey, h.z);
                (c - e, c + e)
            }
            Shape::Cylinder { base, axis, r, len } => {
                let top = base + axis * len;
                let e = Vec3::new(
                    r * (1.0 - axis.x * axis.x).max(0.0).sqrt(),
                    r * (1.0 - axis.y * axis.y).max(0.0).sqrt(),
                    r * (1.0 - axis.z * axis.z).max(0.0).sqrt(),
                );
                (base.min(top) - e, base.max(top) + e)
            }
            Shape::Ellipsoid { c, r } => (c - r, c + r),
        }
    }

    /// Nearest hit `t > t_min` of the ray `o + t·d` with the surface normal there.
    pub(crate) fn intersect(&self, o: Vec3, d: Vec3, t_min: f32) -> Option<(f32, Vec3)> {
        match *self {
            Shape::Box { c, h, yaw } => {
                let (s, co) = yaw.sin_cos();
                // world -> local: rotate by -yaw.
                let rot = |v: Vec3| Vec3::new(co * v.x + s * v.y, -s * v.x + co * v.y, v.z);
                let lo = rot(o - c);
                let ld = rot(d);
                let mut t0 = f32::NEG_INFINITY;
                let mut t1 = f32::INFINITY;
                let mut axis0 = 0usize;
                let mut sign0 = 1.0f32;
                for a in 0..3 {
                    let (oa, da, ha) = (lo[a], ld[a], h[a]);
                    if da.abs() < 1e-12 {
                        if oa.abs() > ha {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / da;
                    let (mut ta, mut tb) = ((-ha - oa) * inv, (ha - oa) * inv);
                    let mut sg = -1.0;
                    if ta > tb {
                        std::mem::swap(&mut ta, &mut tb);
                        sg = 1.0;
                    }
                    if ta > t0 {
                        t0 = ta;
                        axis0 = a;
                        sign0 = sg;
                    }
                    t1 = t1.min(tb);
                    if t0 > t1 {
                        return None;
                    }
                }
                if t0 <= t_min || !t0.is_finite() {
                    return None;
                }
                let mut n = Vec3::ZERO;
                n[axis0] = sign0;
                // local -> world: rotate by +yaw.
                let nw = Vec3::new(co * n.x - s * n.y, s * n.x + co * n.y, n.z);
                Some((t0, nw))
            }
            Shape::Cylinder { base, axis, r, len } => {
                let op = o - base;
                let oa = op.dot(axis);
                let da = d.dot(axis);
                let opp = op - axis * oa;
                let dpp = d - axis * da;
                let mut best: Option<(f32, Vec3)> = None;
                let a = dpp.dot(dpp);
                if a > 1e-12 {
                    let b = 2.0 * opp.dot(dpp);
                    let cc = opp.dot(opp) - r * r;
                    let disc = b * b - 4.0 * a * cc;
                    if disc >= 0.0 {
                        let sq = disc.sqrt();
                        for t in [(-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a)] {
                            if t > t_min {
                                let h = oa + t * da;
                                if (0.0..=len).contains(&h) {
                                    let n = (opp + dpp * t) / r;
                                    best = Some((t, n));
                                    break;
                                }
                            }
                        }
                    }
                }
                if da.abs() > 1e-12 {
                    for (plane, sg) in [(0.0f32, -1.0f32), (len, 1.0)] {
                        let t = (plane - oa) / da;
                        if t > t_min && best.is_none_or(|(bt, _)| t < bt) {
                            let q = opp + dpp * t;
                            if q.dot(q) <= r * r {
                                best = Some((t, axis * sg));
                            }
                        }
                    }
                }
                best
            }
            Shape::Ellipsoid { c, r } => {
                let lo = (o - c) / r;
                let ld = d / r;
                let a = ld.dot(ld);
                let b = 2.0 * lo.dot(ld);
                let cc = lo.dot(lo) - 1.0;
                let disc = b * b - 4.0 * a * cc;
                if disc < 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                for t in [(-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a)] {
                    if t > t_min {
                        let p = o + d * t - c;
                        let n = (p / (r * r)).normalize_or_zero();
                        return Some((t, n));
                    }
                }
                None
            }
        }
    }
}

/// A renderable object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Object {
    /// Geometry.
    pub shape: Shape,
    /// Surface appearance.
    pub mat: Material,
}

/// Light and atmosphere.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lighting {
    /// Unit vector towards the sun (world frame).
    pub sun: Vec3,
    /// Direct sun strength (Lambert term).
    pub sun_strength: f32,
    /// Ambient (sky) term.
    pub ambient: f32,
    /// Gray level of albedo 1 under unit light.
    pub exposure: f32,
    /// Sky gray level at the horizon and at the zenith.
    pub sky_horizon: f32,
    /// Sky gray level at the zenith.
    pub sky_zenith: f32,
    /// Cloud contrast (gray levels).
    pub clouds: f32,
    /// Haze distance (m): colour blends towards the horizon sky as `1 − exp(−t/haze)`.
    pub haze: f32,
}

/// Ground texture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ground {
    /// Mean reflectance of the ground, in [0, 1].
    pub albedo: f32,
    /// Seed of the ground texture.
    pub seed: u32,
}

/// Everything the renderer draws.
#[derive(Clone, Debug, PartialEq)]
pub struct World {
    /// The ground plane (z = 0).
    pub ground: Ground,
    /// Light and atmosphere.
    pub light: Lighting,
    /// Everything standing on the ground.
    pub objects: Vec<Object>,
}

/// A pinhole view: camera centre, world-from-camera rotation columns (right, down,
/// forward), intrinsics, size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// Camera centre (world frame, m).
    pub centre: Vec3,
    /// Camera x axis (world frame, unit).
    pub right: Vec3,
    /// Camera y axis (world frame, unit).
    pub down: Vec3,
    /// Camera z axis, the optical axis (world frame, unit).
    pub forward: Vec3,
    /// Focal length (px).
    pub f: f32,
    /// Principal point column (px).
    pub cx: f32,
    /// Principal point row (px).
    pub cy: f32,
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
}

impl View {
    /// Projects a world point: `(u, v, z_cam)`.
    pub fn project(&self, p: Vec3) -> (f32, f32, f32) {
        let q = p - self.centre;
        let (x, y, z) = (q.dot(self.right), q.dot(self.down), q.dot(self.forward));
        (self.f * x / z + self.cx, self.f * y / z + self.cy, z)
    }
}

#[inline]
fn hash3(x: i32, y: i32, z: i32, seed: u32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f)
        ^ seed.wrapping_mul(0x1656_67b1);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^= h >> 15;
    (h >> 8) as f32 * (2.0 / 16_777_216.0) - 1.0
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Side of the 2-D value-noise lattice table (the lattice repeats every `TABLE` cells).
const TABLE: usize = 256;

fn table() -> &'static [f32] {
    static T: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    T.get_or_init(|| {
        (0..TABLE * TABLE)
            .map(|i| hash3((i % TABLE) as i32, (i / TABLE) as i32, 0, 0x7ab1e))
            .collect()
    })
}

/// 2-D value noise in `[-1, 1]` (lattice values from a table; `seed` shifts the lattice).
#[inline]
pub(crate) fn noise2(x: f32, y: f32, seed: u32) -> f32 {
    noise2_t(table(), x, y, seed)
}

#[inline]
fn noise2_t(t: &[f32], x: f32, y: f32, seed: u32) -> f32 {
    let (fx, fy) = (x.floor(), y.floor());
    let m = TABLE as i32 - 1;
    let ix = (fx as i32).wrapping_add((seed & 0xff) as i32);
    let iy = (fy as i32).wrapping_add(((seed >> 8) & 0xff) as i32);
    let (x0, x1) = ((ix & m) as usize, ((ix + 1) & m) as usize);
    let (y0, y1) = (
        ((iy & m) as usize) * TABLE,
        (((iy + 1) & m) as usize) * TABLE,
    );
    let (tx, ty) = (smooth(x - fx), smooth(y - fy));
    let a = t[y0 + x0];
    let b = t[y0 + x1];
    let c = t[y1 + x0];
    let d = t[y1 + x1];
    let ab = a + (b - a) * tx;
    let cd = c + (d - c) * tx;
    ab + (cd - ab) * ty
}

/// 3-D value noise in `[-1, 1]`.
#[inline]
pub(crate) fn noise3(p: Vec3, seed: u32) -> f32 {
    let f = p.floor();
    let (ix, iy, iz) = (f.x as i32, f.y as i32, f.z as i32);
    let (tx, ty, tz) = (smooth(p.x - f.x), smooth(p.y - f.y), smooth(p.z - f.z));
    let l = |dz: i32| {
        let a = hash3(ix, iy, iz + dz, seed);
        let b = hash3(ix + 1, iy, iz + dz, seed);
        let c = hash3(ix, iy + 1, iz + dz, seed);
        let d = hash3(ix + 1, iy + 1, iz + dz, seed);
        let ab = a + (b - a) * tx;
        let cd = c + (d - c) * tx;
        ab + (cd - ab) * ty
    };
    let z0 = l(0);
    let z1 = l(1);
    z0 + (z1 - z0) * tz
}

/// Ground octaves: (wavelength m, amplitude relative to albedo).
const GROUND_OCTAVES: [(f32, f32); 5] = [
    (6.0, 0.30),
    (1.7, 0.25),
    (0.5, 0.25),
    (0.15, 0.25),
    (0.05, 0.22),
];
/// (sin, cos) of the octave rotations (0.0, 0.7, 1.9, 2.6, 4.1 rad).
const OCTAVE_ROT: [(f32, f32); 5] = [
    (0.0, 1.0),
    (0.644_218, 0.764_842),
    (0.946_300, -0.323_290),
    (0.515_501, -0.856_889),
    (-0.818_277, -0.574_824),
];

impl World {
    fn shade(&self, albedo: f32, n: Vec3) -> f32 {
        let l = &self.light;
        albedo * (l.ambient + l.sun_strength * n.dot(l.sun).max(0.0)) * l.exposure
    }

    fn sky(&self, d: Vec3) -> f32 {
        let l = &self.light;
        let el = d.z.max(0.0);
        let base = l.sky_horizon + (l.sky_zenith - l.sky_horizon) * el.sqrt();
        if l.clouds > 0.0 {
            // Clouds on a plane 800 m up, seen through the direction.
            let k = 800.0 / (d.z.max(0.02));
            let (x, y) = (d.x * k / 300.0, d.y * k / 300.0);
            let c = noise2(x, y, 0x51c0) * 0.7 + noise2(2.3 * x, 2.3 * y, 0x51c1) * 0.3;
            base + l.clouds * c * (el * 8.0).min(1.0)
        } else {
            base
        }
    }

    fn haze(&self, g: f32, t: f32) -> f32 {
        let a = (-t / self.light.haze).exp();
        g * a + self.light.sky_horizon * (1.0 - a)
    }

    fn ground(&self, t: &[f32], p: Vec3, footprint: f32) -> f32 {
        let mut v = 0.0;
        for (i, &(lambda, amp)) in GROUND_OCTAVES.iter().enumerate() {
            let r = lambda / (2.0 * footprint);
            if r <= 1.0 {
                break;
            }
            let fade = smooth(((r - 1.0) / 1.5).clamp(0.0, 1.0));
            // Each octave rotated by a different angle so the table period does not show.
            let (s, c) = OCTAVE_ROT[i];
            let (x, y) = ((c * p.x - s * p.y) / lambda, (s * p.x + c * p.y) / lambda);
            let seed = self
                .ground
                .seed
                .wrapping_add((i as u32).wrapping_mul(0x3b5d));
            v += amp * fade * noise2_t(t, x, y, seed);
        }
        let albedo = (self.ground.albedo * (1.0 + v)).max(0.01);
        self.shade(albedo, Vec3::Z)
    }

    fn object_gray(&self, obj: &Object, p: Vec3, n: Vec3, d: Vec3) -> f32 {
        let m = &obj.mat;
        let q = p / m.scale;
        let tex = noise3(q, m.seed) * 0.65 + noise3(q * 2.7, m.seed ^ 0x9e37) * 0.35;
        let albedo = (m.albedo * (1.0 + m.contrast * tex)).max(0.005);
        let n = if n.dot(d) > 0.0 { -n } else { n };
        self.shade(albedo, n)
    }

    /// Renders one view into `out` (row-major gray levels, unclamped floats).
    pub fn render(&self, view: &View, out: &mut Vec<f32>) {
        let (w, h) = (view.width, view.height);
        out.clear();
        out.resize(w * h, 0.0);
        let mut depth = vec![f32::INFINITY; w * h];
        let inv_f = 1.0 / view.f;
        let tab = table();
        for v in 0..h {
            let dy = (v as f32 - view.cy) * inv_f;
            let row = view.down * dy + view.forward;
            for u in 0..w {
                let dx = (u as f32 - view.cx) * inv_f;
                let d = view.right * dx + row; // not normalised
                let g = if d.z < -1e-5 * d.length() {
                    let s = -view.centre.z / d.z;
                    let p = view.centre + d * s;
                    let len = d.length();
                    let t = s * len;
                    // Pixel footprint on the ground (m): geometric mean of the across
                    // (t/f) and the grazing (t/(f·sin)) extents.
                    let sin = (-d.z / len).max(0.02);
                    let fp = t * inv_f / sin.sqrt();
                    depth[v * w + u] = t;
                    self.haze(self.ground(tab, p, fp), t)
                } else {
                    self.sky(d / d.length())
                };
                out[v * w + u] = g;
            }
        }
        for obj in &self.objects {
            let Some((u0, v0, u1, v1)) = screen_rect(view, &obj.shape) else {
                continue;
            };
            for v in v0..v1 {
                let dy = (v as f32 - view.cy) * inv_f;
                for u in u0..u1 {
                    let dx = (u as f32 - view.cx) * inv_f;
                    let d = (view.right * dx + view.down * dy + view.forward).normalize();
                    if let Some((t, n)) = obj.shape.intersect(view.centre, d, 1e-3) {
                        let i = v * w + u;
                        if t < depth[i] {
                            depth[i] = t;
                            let p = view.centre + d * t;
                            out[i] = self.haze(self.object_gray(obj, p, n, d), t);
                        }
                    }
                }
            }
        }
    }
}

/// Screen rectangle `[u0, u1) × [v0, v1)` covering a shape, or `None` when it is behind the
/// camera or off screen.
fn screen_rect(view: &View, s: &Shape) -> Option<(usize, usize, usize, usize)> {
    let (lo, hi) = s.aabb();
    let mut umin = f32::INFINITY;
    let mut umax = f32::NEG_INFINITY;
    let mut vmin = f32::INFINITY;
    let mut vmax = f32::NEG_INFINITY;
    let mut behind = 0;
    for i in 0..8 {
        let p = Vec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        );
        let (u, v, z) = view.project(p);
        if z <= 0.05 {
            behind += 1;
            continue;
        }
        umin = umin.min(u);
        umax = umax.max(u);
        vmin = vmin.min(v);
        vmax = vmax.max(v);
    }
    let (w, h) = (view.width as f32, view.height as f32);
    if behind == 8 {
        return None;
    }
    if behind > 0 {
        // Straddles the camera plane: test the whole screen.
        return Some((0, 0, view.width, view.height));
    }
    let u0 = (umin - 1.0).floor().clamp(0.0, w) as usize;
    let u1 = (umax + 2.0).ceil().clamp(0.0, w) as usize;
    let v0 = (vmin - 1.0).floor().clamp(0.0, h) as usize;
    let v1 = (vmax + 2.0).ceil().clamp(0.0, h) as usize;
    if u0 >= u1 || v0 >= v1 {
        return None;
    }
    Some((u0, v0, u1, v1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_hit_front_face() {
        let b = Shape::Box {
            c: Vec3::new(0.0, 10.0, 0.0),
            h: Vec3::new(1.0, 0.5, 1.0),
            yaw: 0.0,
        };
        let (t, n) = b
            .intersect(Vec3::ZERO, Vec3::new(0.0, 1.0, 0.0), 0.0)
            .unwrap();
        assert!((t - 9.5).abs() < 1e-5);
        assert!((n - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-6);
        assert!(b
            .intersect(Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0), 0.0)
            .is_none());
    }

    #[test]
    fn cylinder_side_and_cap() {
        let c = Shape::Cylinder {
            base: Vec3::new(0.0, 5.0, 0.0),
            axis: Vec3::Z,
            r: 0.5,
            len: 2.0,
        };
        let (t, _) = c.intersect(Vec3::new(0.0, 0.0, 1.0), Vec3::Y, 0.0).unwrap();
        assert!((t - 4.5).abs() < 1e-5);
        // From above, down onto the top cap.
        let (t, n) = c
            .intersect(Vec3::new(0.0, 5.0, 10.0), -Vec3::Z, 0.0)
            .unwrap();
        assert!((t - 8.0).abs() < 1e-5);
        assert!((n - Vec3::Z).length() < 1e-6);
        assert!(c
            .intersect(Vec3::new(0.0, 0.0, 3.0), Vec3::Y, 0.0)
            .is_none());
    }

    #[test]
    fn ellipsoid_hit() {
        let e = Shape::Ellipsoid {
            c: Vec3::new(0.0, 10.0, 0.0),
            r: Vec3::new(1.0, 2.0, 1.0),
        };
        let (t, n) = e.intersect(Vec3::ZERO, Vec3::Y, 0.0).unwrap();
        assert!((t - 8.0).abs() < 1e-4);
        assert!(n.y < -0.99);
    }

    #[test]
    fn noise_is_bounded_and_deterministic() {
        for i in 0..1000 {
            let x = i as f32 * 0.37;
            let a = noise2(x, -x * 0.5, 7);
            assert!((-1.0..=1.0).contains(&a));
            assert_eq!(a, noise2(x, -x * 0.5, 7));
            let b = noise3(Vec3::new(x, 0.3 * x, -x), 3);
            assert!((-1.0..=1.0).contains(&b));
        }
    }
}
