//! ATG: autonomous trajectory generation.
//!
//! Geometry: the waypoint polyline with every corner rounded by a pair of cubic Bézier
//! spirals (Yang & Sukkarieh 2010, "An analytical continuous-curvature path-smoothing
//! algorithm"): curvature is zero where the curve leaves the straight segment and
//! continuous at the joint, so the path is G2 (continuous curvature). The corner size `d`
//! (distance from the waypoint to where rounding starts) is the one that lets the corner
//! be flown at `v_max` under the turn-rate and lateral-acceleration limits, capped by the
//! segment lengths; when the corner triangle (waypoint, rounding start, rounding end),
//! which contains the curve, is not inside the waypoint's safe set it is checked against
//! the safety regions and shrunk until clear (a tighter, slower corner). Altitude follows
//! a quintic smoothstep between waypoint altitudes (C2).
//!
//! Timing: a time-optimal speed profile along arc length under the ADP limits (classic
//! forward/backward pass): horizontal speed ≤ `v_max`, turn rate `v·κ`, lateral
//! acceleration `v²κ`, tangential acceleration (friction circle), climb rate `v·z'`,
//! vertical acceleration `z''v² + z'a`. Limits are applied with a 3 % reserve and the
//! acceleration budget is split 0.9 horizontal / 0.43 vertical so that the 3-D
//! acceleration magnitude stays below `a_max`. Each cell of the grid has constant
//! tangential acceleration, so sampling is exact kinematics.
//!
//! After fitting, the trajectory is sampled against the safety regions
//! ([`MatrixError::CollisionAfterFit`] if any sample is inside one).

use super::adp::AdpLimits;
use super::app::Waypoint;
use super::{xy, MatrixError, SafetyRegion};
use glam::DVec2;
use std::sync::Arc;

/// Reserve on every limit (the profile uses 97 % of it).
pub(crate) const RESERVE: f64 = 0.97;
/// Share of `a_max` for horizontal acceleration; lateral gets 0.8 of that.
const A_H: f64 = 0.9;
const A_LAT: f64 = 0.8;
/// Share of `a_max` for vertical acceleration (0.9² + 0.43² < 1).
const A_Z: f64 = 0.43;
/// Largest turn at a waypoint (degrees); sharper reversals are infeasible.
pub(crate) const MAX_TURN_DEG: f64 = 175.0;
/// Waypoints closer than this horizontally are duplicates (m).
pub(crate) const DUP_EPS: f64 = 1e-3;

const C1: f64 = 7.2364;
fn c2() -> f64 {
    0.4 * (6f64.sqrt() - 1.0)
}
fn c3() -> f64 {
    (c2() + 4.0) / (C1 + 6.0)
}

/// One geometric piece of the horizontal path.
#[derive(Clone, Debug)]
pub enum Piece {
    /// A straight segment.
    Line {
        /// Start (x, y) in m.
        a: DVec2,
        /// End (x, y) in m.
        b: DVec2,
        /// Length (m).
        len: f64,
    },
    /// A cubic Bézier spiral.
    Bezier {
        /// The four control points (m).
        p: [DVec2; 4],
        /// cumulative chord length at u = k / (table.len() − 1)
        table: Vec<f64>,
    },
}

const BEZ_TABLE: usize = 96;

fn bez_eval(p: &[DVec2; 4], u: f64) -> (DVec2, DVec2, DVec2) {
    let w = 1.0 - u;
    let pos = p[0] * (w * w * w)
        + p[1] * (3.0 * w * w * u)
        + p[2] * (3.0 * w * u * u)
        + p[3] * (u * u * u);
    let d1 =
        ((p[1] - p[0]) * (w * w) + (p[2] - p[1]) * (2.0 * w * u) + (p[3] - p[2]) * (u * u)) * 3.0;
    let d2 = ((p[2] - p[1] * 2.0 + p[0]) * w + (p[3] - p[2] * 2.0 + p[1]) * u) * 6.0;
    (pos, d1, d2)
}

fn simpson(p: &[DVec2; 4], u0: f64, u1: f64) -> f64 {
    let sp = |u: f64| bez_eval(p, u).1.length();
    (u1 - u0) / 6.0 * (sp(u0) + 4.0 * sp(0.5 * (u0 + u1)) + sp(u1))
}

fn bez_kappa(d1: DVec2, d2: DVec2) -> f64 {
    let n = d1.length();
    if n < 1e-12 {
        return 0.0;
    }
    d1.perp_dot(d2) / (n * n * n)
}

impl Piece {
    fn bezier(p: [DVec2; 4]) -> Self {
        // arc length at the knots by Simpson's rule on |B'(u)| (smooth s ↔ u map)
        let mut table = Vec::with_capacity(BEZ_TABLE + 1);
        let mut acc = 0.0;
        table.push(0.0);
        let h = 1.0 / BEZ_TABLE as f64;
        for k in 0..BEZ_TABLE {
            acc += simpson(&p, k as f64 * h, (k + 1) as f64 * h);
            table.push(acc);
        }
        Piece::Bezier { p, table }
    }

    /// Arc length of the piece (m).
    pub fn len(&self) -> f64 {
        match self {
            Piece::Line { len, .. } => *len,
            Piece::Bezier { table, .. } => *table.last().unwrap(),
        }
    }

    /// Position, heading and signed curvature at arc length `s` from the piece start.
    pub fn eval(&self, s: f64) -> (DVec2, f64, f64) {
        match self {
            Piece::Line { a, b, len } => {
                let f = if *len > 0.0 {
                    (s / len).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let d = *b - *a;
                (*a + d * f, d.y.atan2(d.x), 0.0)
            }
            Piece::Bezier { p, table } => {
                let s = s.clamp(0.0, *table.last().unwrap());
                let k = table.partition_point(|&x| x <= s).clamp(1, BEZ_TABLE) - 1;
                let seg = table[k + 1] - table[k];
                let f = if seg > 0.0 { (s - table[k]) / seg } else { 0.0 };
                let h = 1.0 / BEZ_TABLE as f64;
                let uk = k as f64 * h;
                let mut u = uk + f * h;
                // Newton on L(u) = s with Simpson sub-integrals: arc-length exact to O(h⁵)
                for _ in 0..3 {
                    let l = table[k] + simpson(p, uk, u);
                    let sp = bez_eval(p, u).1.length();
                    if sp < 1e-12 {
                        break;
                    }
                    u = (u - (l - s) / sp).clamp(uk, uk + h);
                }
                let (pos, d1, d2) = bez_eval(p, u);
                (pos, d1.y.atan2(d1.x), bez_kappa(d1, d2))
            }
        }
    }
}

/// The corner pair of Bézier spirals at waypoint `w` with unit vectors `u1` (back along
/// the incoming segment) and `u2` (along the outgoing one), size `d`.
fn corner(w: DVec2, u1: DVec2, u2: DVec2, d: f64) -> [[DVec2; 4]; 2] {
    let h = c3() * d;
    let g = c2() * c3() * d;
    let b0 = w + u1 * d;
    let b1 = b0 - u1 * g;
    let b2 = b1 - u1 * h;
    let e0 = w + u2 * d;
    let e1 = e0 - u2 * g;
    let e2 = e1 - u2 * h;
    let b3 = b2 + (e2 - b2) * 0.5;
    [[b0, b1, b2, b3], [b3, e2, e1, e0]]
}

/// Peak |curvature| of a corner of turning angle `gamma` (radians) with `d = 1`; a corner
/// of size `d` peaks at `corner_curvature_coeff(gamma) / d`.
pub(crate) fn corner_curvature_coeff(gamma: f64) -> f64 {
    let u1 = DVec2::NEG_X;
    let u2 = DVec2::new(gamma.cos(), gamma.sin());
    let [c, _] = corner(DVec2::ZERO, u1, u2, 1.0);
    (0..=200)
        .map(|k| {
            let (_, d1, d2) = bez_eval(&c, k as f64 / 200.0);
            bez_kappa(d1, d2).abs()
        })
        .fold(0.0, f64::max)
        * 1.01
}

/// Horizontal geometry plus the altitude profile.
#[derive(Clone, Debug)]
pub struct Geometry {
    /// The horizontal pieces in path order.
    pub pieces: Vec<Piece>,
    starts: Vec<f64>,
    /// Total horizontal arc length (m).
    pub length: f64,
    /// (s, z) knots: altitude at each waypoint's arc position.
    pub zknots: Vec<(f64, f64)>,
    /// Arc position of each input waypoint (corner midpoint for interior ones).
    pub waypoint_s: Vec<f64>,
    /// Dense (s from the piece start, |κ|) samples of each Bézier piece (empty for lines),
    /// so that narrow curvature peaks are never missed by the profile grid.
    ktab: Vec<Vec<(f64, f64)>>,
}

/// Samples per Bézier piece in [`Geometry`]'s curvature table.
const KTAB: usize = 1024;

/// A geometric sample of the path.
#[derive(Clone, Copy, Debug)]
pub struct GeomSample {
    /// Position (x, y, z) in m.
    pub p: [f64; 3],
    /// Tangent heading (rad, from +x, CCW).
    pub heading: f64,
    /// Signed horizontal curvature (1/m, + = left turn).
    pub kappa: f64,
    /// Altitude slope dz/ds.
    pub dz: f64,
    /// Altitude curvature d²z/ds² (1/m).
    pub ddz: f64,
}

impl Geometry {
    /// Bounds on |κ| over `[s0, s1]` from the dense curvature tables, and on |z'|, |z''|
    /// over altitude segments shorter than `short` that overlap it (grid sampling could
    /// miss their peaks).
    fn feature_bounds(&self, s0: f64, s1: f64, short: f64) -> (f64, f64, f64) {
        let (mut k, mut zp, mut zpp) = (0.0f64, 0.0f64, 0.0f64);
        let i0 = self.starts.partition_point(|&x| x <= s0).max(1) - 1;
        for i in i0..self.pieces.len() {
            let a = self.starts[i];
            if a > s1 {
                break;
            }
            let tab = &self.ktab[i];
            if tab.is_empty() {
                continue;
            }
            let step = tab.last().unwrap().0 / KTAB as f64;
            let lo = s0 - a - step;
            let hi = s1 - a + step;
            let j0 = tab.partition_point(|e| e.0 < lo);
            for e in &tab[j0..] {
                if e.0 > hi {
                    break;
                }
                k = k.max(e.1);
            }
        }
        for w in self.zknots.windows(2) {
            let ((a, z0), (b, z1)) = (w[0], w[1]);
            let l = b - a;
            if b < s0 || a > s1 || l <= 0.0 || l >= short {
                continue;
            }
            let dz = (z1 - z0).abs();
            zp = zp.max(1.875 * dz / l);
            zpp = zpp.max(5.7735 * dz / (l * l));
        }
        (k * 1.01, zp, zpp)
    }

    /// The geometry at arc length `s` (m; clamped to the path).
    pub fn sample(&self, s: f64) -> GeomSample {
        let s = s.clamp(0.0, self.length);
        let i = self
            .starts
            .partition_point(|&x| x <= s)
            .clamp(1, self.pieces.len())
            - 1;
        let (q, heading, kappa) = self.pieces[i].eval(s - self.starts[i]);
        let (z, dz, ddz) = self.z_at(s);
        GeomSample {
            p: [q.x, q.y, z],
            heading,
            kappa,
            dz,
            ddz,
        }
    }

    fn z_at(&self, s: f64) -> (f64, f64, f64) {
        let k = &self.zknots;
        let j = k.partition_point(|&(x, _)| x <= s).clamp(1, k.len() - 1) - 1;
        let (s0, z0) = k[j];
        let (s1, z1) = k[j + 1];
        let l = s1 - s0;
        if l <= 0.0 {
            return (z1, 0.0, 0.0);
        }
        let x = ((s - s0) / l).clamp(0.0, 1.0);
        let dz = z1 - z0;
        let sm = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
        let d1 = 30.0 * x * x * (1.0 - x) * (1.0 - x);
        let d2 = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x);
        (z0 + dz * sm, dz * d1 / l, dz * d2 / (l * l))
    }
}

/// State on a trajectory at one time.
#[derive(Clone, Copy, Debug)]
pub struct TrajState {
    /// Time from the trajectory start (s).
    pub t: f64,
    /// Arc length along the geometry (m).
    pub s: f64,
    /// Position (x, y, z) in m.
    pub p: [f64; 3],
    /// Heading (rad, from +x, CCW).
    pub heading: f64,
    /// Horizontal speed (m/s).
    pub speed: f64,
    /// Tangential acceleration (m/s²).
    pub accel: f64,
    /// Signed horizontal curvature (1/m).
    pub kappa: f64,
    /// Turn rate ψ̇ = v·κ (rad/s).
    pub turn_rate: f64,
    /// Climb rate ż (m/s).
    pub climb_rate: f64,
}

/// A time-parameterised trajectory: geometry plus a speed profile on an arc-length grid.
#[derive(Clone, Debug)]
pub struct Trajectory {
    /// The path (shared with the braking segments cut from it).
    pub geom: Arc<Geometry>,
    /// Input waypoints (with their safe sets).
    pub waypoints: Vec<Waypoint>,
    /// Limits the profile was fitted under.
    pub limits: AdpLimits,
    s: Vec<f64>,
    v: Vec<f64>,
    t: Vec<f64>,
    /// Path points at grid nodes (even) and cell midpoints (odd), for conflict checks.
    pts: Vec<[f64; 3]>,
}

fn grid_points(geom: &Geometry, s: &[f64]) -> Vec<[f64; 3]> {
    let mut out = Vec::with_capacity(2 * s.len());
    for (i, &si) in s.iter().enumerate() {
        out.push(geom.sample(si).p);
        if i + 1 < s.len() {
            out.push(geom.sample(0.5 * (si + s[i + 1])).p);
        }
    }
    out
}

/// Fitting options.
#[derive(Clone, Copy, Debug)]
pub struct AtgConfig {
    /// Arc-length grid step of the speed profile (m).
    pub ds: f64,
}

impl Default for AtgConfig {
    fn default() -> Self {
        Self { ds: 0.25 }
    }
}

/// Builds the rounded geometry. `regions` are the safety regions the corners must avoid.
fn build_geometry(
    wps: &[Waypoint],
    limits: &AdpLimits,
    regions: &[SafetyRegion],
) -> Result<Geometry, MatrixError> {
    let n = wps.len();
    let p: Vec<DVec2> = wps.iter().map(|w| xy(w.p)).collect();
    let turn = turn_angles(&p)?;
    let ds_corner = corner_cuts(wps, &p, &turn, limits, regions)?;
    let (pieces, waypoint_s) = chain_pieces(&p, &ds_corner);
    let mut starts = Vec::with_capacity(pieces.len());
    let mut acc = 0.0;
    for pc in &pieces {
        starts.push(acc);
        acc += pc.len();
    }
    let zknots = (0..n).map(|i| (waypoint_s[i], wps[i].p[2])).collect();
    let ktab = pieces.iter().map(curvature_table).collect();
    Ok(Geometry {
        pieces,
        starts,
        length: acc,
        zknots,
        waypoint_s,
        ktab,
    })
}

/// The turn angle at every inner waypoint (0 at the ends); a reversal is an error.
fn turn_angles(p: &[DVec2]) -> Result<Vec<f64>, MatrixError> {
    let n = p.len();
    let mut turn = vec![0.0; n];
    for i in 1..n - 1 {
        let u_in = (p[i] - p[i - 1]).normalize();
        let u_out = (p[i + 1] - p[i]).normalize();
        let gamma = u_in.dot(u_out).clamp(-1.0, 1.0).acos();
        if gamma.to_degrees() > MAX_TURN_DEG {
            return Err(MatrixError::Infeasible(format!(
                "waypoint {i} reverses direction ({:.1}° turn > {MAX_TURN_DEG}°)",
                gamma.to_degrees()
            )));
        }
        turn[i] = gamma;
    }
    Ok(turn)
}

/// How far before and after each inner waypoint its corner is cut (0: no rounding): as
/// far as flying the corner at v_max allows, within half of each adjacent segment (all
/// of the first and last), shrunk until the corner triangle is clear of the regions.
fn corner_cuts(
    wps: &[Waypoint],
    p: &[DVec2],
    turn: &[f64],
    limits: &AdpLimits,
    regions: &[SafetyRegion],
) -> Result<Vec<f64>, MatrixError> {
    let n = wps.len();
    let seg: Vec<f64> = p.windows(2).map(|w| w[0].distance(w[1])).collect();
    let ell: Vec<_> = regions.iter().map(|r| r.ellipse()).collect();
    // curvature that lets a corner be flown at v_max
    let kappa_fast = (RESERVE * limits.turn_rate_max / limits.v_max)
        .min(RESERVE * A_H * A_LAT * limits.a_max / (limits.v_max * limits.v_max));
    let mut ds_corner = vec![0.0; n];
    for i in 1..n - 1 {
        if turn[i] < 1e-4 {
            continue;
        }
        let cap_in = if i == 1 { seg[0] } else { 0.5 * seg[i - 1] };
        let cap_out = if i == n - 2 { seg[i] } else { 0.5 * seg[i] };
        let coeff = corner_curvature_coeff(turn[i]);
        let mut d = (coeff / kappa_fast).min(cap_in).min(cap_out) * 0.999;
        let u1 = (p[i - 1] - p[i]).normalize();
        let u2 = (p[i + 1] - p[i]).normalize();
        let mut tries = 0;
        while d > wps[i].safe_radius {
            let b0 = p[i] + u1 * d;
            let e0 = p[i] + u2 * d;
            if ell.iter().all(|e| !e.triangle_hits(p[i], b0, e0)) {
                break;
            }
            d *= 0.8;
            tries += 1;
            if tries > 60 {
                return Err(MatrixError::Infeasible(format!(
                    "corner at waypoint {i} cannot be rounded clear of the obstacles"
                )));
            }
        }
        if limits.v_min > 0.0 {
            let k_min = (RESERVE * limits.turn_rate_max / limits.v_min)
                .min(RESERVE * A_H * A_LAT * limits.a_max / (limits.v_min * limits.v_min));
            if coeff / d > k_min {
                return Err(MatrixError::Infeasible(format!(
                    "corner at waypoint {i} needs radius {:.1} m < minimum turn radius at v_min",
                    d / coeff
                )));
            }
        }
        ds_corner[i] = d;
    }
    Ok(ds_corner)
}

/// Lines between the corners and two Bézier halves per rounded corner; the arc length at
/// each waypoint (a rounded corner's midpoint).
fn chain_pieces(p: &[DVec2], ds_corner: &[f64]) -> (Vec<Piece>, Vec<f64>) {
    let n = p.len();
    let mut pieces = Vec::new();
    let mut waypoint_s = vec![0.0; n];
    let mut cur = p[0];
    let mut s_acc = 0.0;
    let push_line = |pieces: &mut Vec<Piece>, a: DVec2, b: DVec2, s_acc: &mut f64| {
        let len = a.distance(b);
        if len > 1e-9 {
            pieces.push(Piece::Line { a, b, len });
            *s_acc += len;
        }
    };
    for i in 1..n {
        if i < n - 1 && ds_corner[i] > 0.0 {
            let u1 = (p[i - 1] - p[i]).normalize();
            let u2 = (p[i + 1] - p[i]).normalize();
            let [c1, c2] = corner(p[i], u1, u2, ds_corner[i]);
            push_line(&mut pieces, cur, c1[0], &mut s_acc);
            let b1 = Piece::bezier(c1);
            s_acc += b1.len();
            pieces.push(b1);
            waypoint_s[i] = s_acc;
            let b2 = Piece::bezier(c2);
            s_acc += b2.len();
            pieces.push(b2);
            cur = c2[3];
        } else {
            push_line(&mut pieces, cur, p[i], &mut s_acc);
            cur = p[i];
            waypoint_s[i] = s_acc;
        }
    }
    (pieces, waypoint_s)
}

/// A Bézier piece's `(arc length, |curvature|)` table at `KTAB + 1` parameters (empty for
/// a line).
fn curvature_table(pc: &Piece) -> Vec<(f64, f64)> {
    match pc {
        Piece::Line { .. } => Vec::new(),
        Piece::Bezier { p, .. } => {
            let mut out = Vec::with_capacity(KTAB + 1);
            let mut prev = p[0];
            let mut s = 0.0;
            for k in 0..=KTAB {
                let (q, d1, d2) = bez_eval(p, k as f64 / KTAB as f64);
                s += prev.distance(q);
                prev = q;
                out.push((s, bez_kappa(d1, d2).abs()));
            }
            out
        }
    }
}

/// Per-cell limits of the profile.
struct CellLimits {
    vcap: Vec<f64>,
    at: Vec<f64>,
}

fn cell_limits(geom: &Geometry, s: &[f64], lim: &AdpLimits) -> CellLimits {
    let ah = RESERVE * A_H * lim.a_max;
    let alat = A_LAT * ah;
    let az = RESERVE * A_Z * lim.a_max;
    let om = RESERVE * lim.turn_rate_max;
    let cl = RESERVE * lim.climb_rate_max;
    let vm = lim.v_max * 0.999;
    let mut vcap = Vec::with_capacity(s.len() - 1);
    let mut at = Vec::with_capacity(s.len() - 1);
    let mut prev = geom.sample(s[0]);
    for w in s.windows(2) {
        let mid = geom.sample(0.5 * (w[0] + w[1]));
        let end = geom.sample(w[1]);
        let (ks, zps, zpps) = geom.feature_bounds(w[0], w[1], 8.0 * (w[1] - w[0]));
        let k = prev
            .kappa
            .abs()
            .max(mid.kappa.abs())
            .max(end.kappa.abs())
            .max(ks);
        let zp = prev.dz.abs().max(mid.dz.abs()).max(end.dz.abs()).max(zps);
        let zpp = prev
            .ddz
            .abs()
            .max(mid.ddz.abs())
            .max(end.ddz.abs())
            .max(zpps);
        let mut v = vm;
        if k > 0.0 {
            v = v.min(om / k).min((alat / k).sqrt());
        }
        if zp > 0.0 {
            v = v.min(cl / zp);
        }
        if zpp > 0.0 {
            v = v.min((0.5 * az / zpp).sqrt());
        }
        let mut a = (ah * ah - (v * v * k).powi(2)).max(0.0).sqrt();
        if zp > 0.0 {
            a = a.min(0.5 * az / zp);
        }
        vcap.push(v);
        at.push(a);
        prev = end;
    }
    CellLimits { vcap, at }
}

fn grid(s0: f64, s1: f64, ds: f64) -> Vec<f64> {
    let n = (((s1 - s0) / ds).ceil() as usize).max(1);
    (0..=n)
        .map(|k| s0 + (s1 - s0) * k as f64 / n as f64)
        .collect()
}

/// Forward/backward time-optimal speed profile on grid `s`.
fn profile(
    geom: &Geometry,
    s: &[f64],
    lim: &AdpLimits,
    v_init: f64,
    v_end: f64,
) -> Result<(Vec<f64>, Vec<f64>), MatrixError> {
    let cells = cell_limits(geom, s, lim);
    let n = s.len();
    let mut vlim = vec![f64::INFINITY; n];
    for (c, &v) in cells.vcap.iter().enumerate() {
        vlim[c] = vlim[c].min(v);
        vlim[c + 1] = vlim[c + 1].min(v);
    }
    let mut v = vlim.clone();
    v[0] = v[0].min(v_init);
    for i in 0..n - 1 {
        let ds = s[i + 1] - s[i];
        v[i + 1] = v[i + 1].min((v[i] * v[i] + 2.0 * cells.at[i] * ds).sqrt());
    }
    v[n - 1] = v[n - 1].min(v_end);
    for i in (0..n - 1).rev() {
        let ds = s[i + 1] - s[i];
        v[i] = v[i].min((v[i + 1] * v[i + 1] + 2.0 * cells.at[i] * ds).sqrt());
    }
    if lim.v_min > 0.0 {
        for (i, &vi) in v.iter().enumerate() {
            let endpoint_ok = (i == 0 && vi >= v_init.min(lim.v_min))
                || (i == n - 1 && vi >= v_end.min(lim.v_min));
            if vi < lim.v_min * (1.0 - 1e-9) && !endpoint_ok {
                return Err(MatrixError::Infeasible(format!(
                    "speed {vi:.2} m/s needed at s = {:.1} m is below v_min {}",
                    s[i], lim.v_min
                )));
            }
        }
    }
    let mut t = vec![0.0; n];
    for i in 0..n - 1 {
        let sum = v[i] + v[i + 1];
        if sum <= 1e-12 {
            return Err(MatrixError::Infeasible(format!(
                "zero speed at s = {:.1} m",
                s[i]
            )));
        }
        t[i + 1] = t[i] + 2.0 * (s[i + 1] - s[i]) / sum;
    }
    Ok((v, t))
}

fn validate_waypoints(wps: &[Waypoint]) -> Result<(), MatrixError> {
    if wps.len() < 2 {
        return Err(MatrixError::TooFewWaypoints(wps.len()));
    }
    for (i, w) in wps.iter().enumerate() {
        if !w.p.iter().all(|v| v.is_finite()) {
            return Err(MatrixError::InvalidWaypoint {
                index: i,
                field: "p",
                reason: format!("{:?} is not finite", w.p),
            });
        }
        if w.safe_radius.is_nan() || w.safe_radius < 0.0 {
            return Err(MatrixError::InvalidWaypoint {
                index: i,
                field: "safe_radius",
                reason: format!("{} must be ≥ 0", w.safe_radius),
            });
        }
    }
    for (i, w) in wps.windows(2).enumerate() {
        if xy(w[0].p).distance(xy(w[1].p)) < DUP_EPS {
            return Err(MatrixError::DuplicateWaypoint { index: i });
        }
    }
    Ok(())
}

/// Fits a trajectory through `wps` starting at horizontal speed `v_init` and ending at
/// `v_end`, under `limits`, clear of `regions`.
pub fn fit(
    wps: &[Waypoint],
    limits: &AdpLimits,
    v_init: f64,
    v_end: f64,
    regions: &[SafetyRegion],
    cfg: &AtgConfig,
) -> Result<Trajectory, MatrixError> {
    limits.validate()?;
    validate_waypoints(wps)?;
    for (name, v) in [("v_init", v_init), ("v_end", v_end)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(MatrixError::InvalidConfig {
                field: name,
                reason: format!("{v} must be finite and ≥ 0"),
            });
        }
    }
    if !(cfg.ds.is_finite() && cfg.ds > 0.0) {
        return Err(MatrixError::InvalidConfig {
            field: "ds",
            reason: format!("{} must be > 0", cfg.ds),
        });
    }
    let geom = build_geometry(wps, limits, regions)?;
    let s = grid(0.0, geom.length, cfg.ds);
    let (v, t) = profile(&geom, &s, limits, v_init, v_end)?;
    let pts = grid_points(&geom, &s);
    let traj = Trajectory {
        geom: Arc::new(geom),
        waypoints: wps.to_vec(),
        limits: *limits,
        s,
        v,
        t,
        pts,
    };
    if let Some((id, s)) = traj.first_conflict(0.0, regions) {
        return Err(MatrixError::CollisionAfterFit { id, s });
    }
    Ok(traj)
}

impl Trajectory {
    /// Duration (s).
    pub fn duration(&self) -> f64 {
        *self.t.last().unwrap()
    }
    /// Arc length at the start of this trajectory (non-zero for braking segments).
    pub(crate) fn s_begin(&self) -> f64 {
        self.s[0]
    }
    /// Arc length at the end (m).
    pub(crate) fn s_end(&self) -> f64 {
        *self.s.last().unwrap()
    }
    /// Arc length flown along it (m).
    pub fn length(&self) -> f64 {
        self.s_end() - self.s_begin()
    }

    /// State at time `t` (seconds from the trajectory start; clamped to its span).
    pub fn sample(&self, t: f64) -> TrajState {
        let t = t.clamp(0.0, self.duration());
        let n = self.t.len();
        let i = self.t.partition_point(|&x| x <= t).clamp(1, n - 1) - 1;
        let ds = self.s[i + 1] - self.s[i];
        let (v0, v1) = (self.v[i], self.v[i + 1]);
        let a = if ds > 0.0 {
            (v1 * v1 - v0 * v0) / (2.0 * ds)
        } else {
            0.0
        };
        let tau = t - self.t[i];
        let v = (v0 + a * tau).max(0.0);
        let s = (self.s[i] + v0 * tau + 0.5 * a * tau * tau).clamp(self.s[i], self.s[i + 1]);
        let g = self.geom.sample(s);
        TrajState {
            t,
            s,
            p: g.p,
            heading: g.heading,
            speed: v,
            accel: a,
            kappa: g.kappa,
            turn_rate: v * g.kappa,
            climb_rate: v * g.dz,
        }
    }

    /// Time at which arc length `s` is reached.
    pub fn time_at_s(&self, s: f64) -> f64 {
        let n = self.s.len();
        let s = s.clamp(self.s[0], self.s[n - 1]);
        let i = self.s.partition_point(|&x| x <= s).clamp(1, n - 1) - 1;
        let ds = self.s[i + 1] - self.s[i];
        let f = if ds > 0.0 { (s - self.s[i]) / ds } else { 0.0 };
        // exact for constant acceleration: v² linear in s
        let v0 = self.v[i];
        let v = (v0 * v0 + f * (self.v[i + 1].powi(2) - v0 * v0))
            .max(0.0)
            .sqrt();
        let dt = if v0 + v > 1e-12 {
            2.0 * (s - self.s[i]) / (v0 + v)
        } else {
            0.0
        };
        self.t[i] + dt
    }

    /// First grid sample at or after time `t_from` inside a safety region: (id, s).
    pub(crate) fn first_conflict(
        &self,
        t_from: f64,
        regions: &[SafetyRegion],
    ) -> Option<(u32, f64)> {
        if regions.is_empty() {
            return None;
        }
        let st = self.sample(t_from);
        if let Some(r) = regions.iter().find(|r| r.contains(st.p)) {
            return Some((r.id, st.s));
        }
        let i0 = self.s.partition_point(|&x| x < st.s);
        // bounding circles (horizontal) for a quick reject
        let bound: Vec<(f64, f64, f64)> = regions
            .iter()
            .map(|r| (r.centre[0], r.centre[1], r.axes[0].max(r.axes[1]).powi(2)))
            .collect();
        for k in 2 * i0..self.pts.len() {
            let p = self.pts[k];
            for (r, b) in regions.iter().zip(&bound) {
                if (p[0] - b.0).powi(2) + (p[1] - b.1).powi(2) < b.2 && r.contains(p) {
                    let s = if k % 2 == 0 {
                        self.s[k / 2]
                    } else {
                        0.5 * (self.s[k / 2] + self.s[k / 2 + 1])
                    };
                    return Some((r.id, s));
                }
            }
        }
        None
    }

    /// The same path from time `t`, braking to a stop as hard as the limits allow
    /// (the documented abort manoeuvre).
    pub(crate) fn braking_from(
        &self,
        t: f64,
        limits: &AdpLimits,
        cfg: &AtgConfig,
    ) -> Result<Trajectory, MatrixError> {
        limits.validate()?;
        let st = self.sample(t);
        let s0 = st.s;
        let geom = &self.geom;
        // find the stopping point by integrating the available deceleration
        let fine = grid(s0, geom.length.max(s0 + 1e-6), cfg.ds.min(0.25));
        let cells = cell_limits(geom, &fine, limits);
        let mut v = st.speed;
        let mut s_stop = *fine.last().unwrap();
        for (i, w) in fine.windows(2).enumerate() {
            let v2n = v * v - 2.0 * cells.at[i] * (w[1] - w[0]);
            if v2n <= 0.0 {
                s_stop = w[1];
                break;
            }
            v = v2n.sqrt();
        }
        let s = grid(s0, s_stop.max(s0 + 1e-3), cfg.ds);
        let (v, t) = profile(geom, &s, limits, st.speed, 0.0)?;
        let pts = grid_points(geom, &s);
        Ok(Trajectory {
            geom: self.geom.clone(),
            waypoints: self.waypoints.clone(),
            limits: *limits,
            s,
            v,
            t,
            pts,
        })
    }

    /// Arc positions of the input waypoints.
    pub(crate) fn waypoint_s(&self) -> &[f64] {
        &self.geom.waypoint_s
    }

    /// Horizontal path polyline (for plots), every `step` metres.
    pub(crate) fn polyline(&self, step: f64) -> Vec<[f64; 3]> {
        grid(self.s_begin(), self.s_end(), step.max(0.05))
            .into_iter()
            .map(|s| self.geom.sample(s).p)
            .collect()
    }
}

/// Extremes of a trajectory measured by finite differences of sampled positions only
/// (independent of the profile's own bookkeeping): used to check ADP limits.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MeasuredRates {
    /// Largest horizontal speed (m/s).
    pub max_speed: f64,
    /// Largest tangential acceleration magnitude (m/s²).
    pub max_accel: f64,
    /// Largest |ψ̇| (rad/s).
    pub max_turn_rate: f64,
    /// Largest |ż| (m/s).
    pub max_climb_rate: f64,
    /// Smallest turn radius v/|ψ̇| seen at speeds above 0.5 m/s.
    pub min_turn_radius: f64,
}

/// Samples `traj` every `dt` seconds and measures speed, 3-D acceleration, turn rate and
/// climb rate by central differences of positions.
pub fn measure(traj: &Trajectory, dt: f64) -> MeasuredRates {
    let n = (traj.duration() / dt).floor() as usize;
    let pos: Vec<[f64; 3]> = (0..=n).map(|k| traj.sample(k as f64 * dt).p).collect();
    let mut m = MeasuredRates {
        min_turn_radius: f64::INFINITY,
        ..Default::default()
    };
    let vel: Vec<[f64; 3]> = pos
        .windows(2)
        .map(|w| {
            [
                (w[1][0] - w[0][0]) / dt,
                (w[1][1] - w[0][1]) / dt,
                (w[1][2] - w[0][2]) / dt,
            ]
        })
        .collect();
    for v in &vel {
        m.max_speed = m.max_speed.max((v[0] * v[0] + v[1] * v[1]).sqrt());
        m.max_climb_rate = m.max_climb_rate.max(v[2].abs());
    }
    for w in vel.windows(2) {
        let a = [
            (w[1][0] - w[0][0]) / dt,
            (w[1][1] - w[0][1]) / dt,
            (w[1][2] - w[0][2]) / dt,
        ];
        m.max_accel = m
            .max_accel
            .max((a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt());
        let s0 = (w[0][0] * w[0][0] + w[0][1] * w[0][1]).sqrt();
        let s1 = (w[1][0] * w[1][0] + w[1][1] * w[1][1]).sqrt();
        if s0 > 0.05 && s1 > 0.05 {
            let h0 = w[0][1].atan2(w[0][0]);
            let h1 = w[1][1].atan2(w[1][0]);
            let r = super::wrap_angle(h1 - h0).abs() / dt;
            m.max_turn_rate = m.max_turn_rate.max(r);
            let v = 0.5 * (s0 + s1);
            if v > 0.5 && r > 1e-9 {
                m.min_turn_radius = m.min_turn_radius.min(v / r);
            }
        }
    }
    m
}

impl MeasuredRates {
    /// Checks against `lim` with a relative tolerance for the finite differences; returns
    /// a description of the first violation.
    pub fn check(&self, lim: &AdpLimits, rel_tol: f64) -> Result<(), String> {
        let t = 1.0 + rel_tol;
        if self.max_speed > lim.v_max * t {
            return Err(format!("speed {:.3} > v_max {}", self.max_speed, lim.v_max));
        }
        if self.max_accel > lim.a_max * t {
            return Err(format!(
                "acceleration {:.3} > a_max {}",
                self.max_accel, lim.a_max
            ));
        }
        if self.max_turn_rate > lim.turn_rate_max * t {
            return Err(format!(
                "turn rate {:.4} > turn_rate_max {}",
                self.max_turn_rate, lim.turn_rate_max
            ));
        }
        if self.max_climb_rate > lim.climb_rate_max * t {
            return Err(format!(
                "climb rate {:.3} > climb_rate_max {}",
                self.max_climb_rate, lim.climb_rate_max
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wp(x: f64, y: f64, z: f64) -> Waypoint {
        Waypoint {
            p: [x, y, z],
            safe_radius: 100.0,
            route_index: None,
        }
    }

    #[test]
    fn corner_is_g2_and_peak_curvature_scales() {
        let g = 1.2;
        let k1 = corner_curvature_coeff(g);
        let [a, b] = corner(
            DVec2::ZERO,
            DVec2::NEG_X,
            DVec2::new(g.cos(), g.sin()),
            10.0,
        );
        let pa = Piece::bezier(a);
        let pb = Piece::bezier(b);
        let (_, h0, k0) = pa.eval(0.0);
        let (_, ha, ka) = pa.eval(pa.len());
        let (_, hb, kb) = pb.eval(0.0);
        let (_, he, ke) = pb.eval(pb.len());
        assert!(
            k0.abs() < 1e-9 && ke.abs() < 1e-9,
            "zero curvature at the ends"
        );
        assert!(
            (ka - kb).abs() < 1e-6 * ka.abs().max(1.0),
            "curvature continuous: {ka} {kb}"
        );
        assert!(super::super::wrap_angle(ha - hb).abs() < 1e-9);
        assert!(h0.abs() < 1e-9 && (he - g).abs() < 1e-9);
        let peak = (0..=400)
            .map(|k| pa.eval(pa.len() * k as f64 / 400.0).2.abs())
            .fold(0.0, f64::max);
        assert!(
            peak <= k1 / 10.0 && peak > 0.95 * k1 / 10.0 / 1.01,
            "{peak} vs {}",
            k1 / 10.0
        );
    }

    #[test]
    fn fitted_trajectory_respects_limits() {
        let wps = [
            wp(0.0, 0.0, 20.0),
            wp(60.0, 0.0, 25.0),
            wp(80.0, 40.0, 35.0),
            wp(40.0, 70.0, 30.0),
            wp(45.0, 120.0, 30.0),
        ];
        for lim in [
            AdpLimits::default(),
            AdpLimits {
                turn_rate_max: 0.1,
                a_max: 1.0,
                climb_rate_max: 0.5,
                ..Default::default()
            },
        ] {
            let tr = fit(&wps, &lim, 0.0, 0.0, &[], &AtgConfig::default()).unwrap();
            let m = measure(&tr, 0.05);
            m.check(&lim, 1e-3)
                .unwrap_or_else(|e| panic!("{lim:?}: {e}"));
            assert!(m.max_speed > 0.5 * lim.v_max, "reaches speed: {m:?}");
            let end = tr.sample(tr.duration());
            assert!(xy(end.p).distance(DVec2::new(45.0, 120.0)) < 1e-6 && end.speed < 1e-9);
            assert!((end.p[2] - 30.0).abs() < 1e-9);
        }
    }

    #[test]
    fn tighter_limits_take_longer() {
        let wps = [
            wp(0.0, 0.0, 20.0),
            wp(50.0, 0.0, 20.0),
            wp(50.0, 50.0, 20.0),
        ];
        let fast = fit(
            &wps,
            &AdpLimits::default(),
            0.0,
            0.0,
            &[],
            &AtgConfig::default(),
        )
        .unwrap();
        let lim = AdpLimits {
            turn_rate_max: 0.1,
            ..Default::default()
        };
        let slow = fit(&wps, &lim, 0.0, 0.0, &[], &AtgConfig::default()).unwrap();
        assert!(slow.duration() > fast.duration());
        // straight-line time lower bound: accelerate/decelerate at a_max, cruise at v_max
        let l = fast.length();
        let (v, a) = (10.0, 3.0);
        assert!(fast.duration() >= l / v + v / a - 1e-6);
    }

    #[test]
    fn corners_keep_clear_of_obstacles() {
        // obstacle just inside the corner: the rounding must shrink to avoid it
        let reg = SafetyRegion {
            id: 9,
            centre: [45.0, 5.0, 20.0],
            axes: [3.0, 3.0, 50.0],
            yaw: 0.0,
        };
        let mut wps = vec![
            wp(0.0, 0.0, 20.0),
            wp(50.0, 0.0, 20.0),
            wp(50.0, 60.0, 20.0),
        ];
        wps[1].safe_radius = reg.ellipse().clearance_lb(DVec2::new(50.0, 0.0));
        let tr = fit(
            &wps,
            &AdpLimits::default(),
            0.0,
            0.0,
            &[reg],
            &AtgConfig::default(),
        )
        .unwrap();
        assert!(tr.first_conflict(0.0, &[reg]).is_none());
        for p in tr.polyline(0.1) {
            assert!(!reg.contains(p));
        }
        // a path straight through an obstacle is reported after fitting
        let reg2 = SafetyRegion {
            centre: [25.0, 0.0, 20.0],
            ..reg
        };
        let e = fit(
            &wps,
            &AdpLimits::default(),
            0.0,
            0.0,
            &[reg2],
            &AtgConfig::default(),
        )
        .unwrap_err();
        assert!(
            matches!(e, MatrixError::CollisionAfterFit { id: 9, .. }),
            "{e}"
        );
    }

    #[test]
    fn bad_waypoints_and_limits_are_errors() {
        let c = AtgConfig::default();
        let l = AdpLimits::default();
        let e = fit(&[wp(0.0, 0.0, 0.0)], &l, 0.0, 0.0, &[], &c).unwrap_err();
        assert!(matches!(e, MatrixError::TooFewWaypoints(1)));
        let e = fit(
            &[wp(0.0, 0.0, 0.0), wp(0.0, 0.0, 5.0), wp(9.0, 0.0, 0.0)],
            &l,
            0.0,
            0.0,
            &[],
            &c,
        )
        .unwrap_err();
        assert!(
            matches!(e, MatrixError::DuplicateWaypoint { index: 0 }),
            "{e}"
        );
        let e = fit(
            &[wp(0.0, 0.0, 0.0), wp(f64::NAN, 0.0, 5.0)],
            &l,
            0.0,
            0.0,
            &[],
            &c,
        )
        .unwrap_err();
        assert!(e.to_string().contains("waypoint 1"), "{e}");
        let bad = AdpLimits {
            climb_rate_max: 0.0,
            ..l
        };
        let e = fit(
            &[wp(0.0, 0.0, 0.0), wp(9.0, 0.0, 0.0)],
            &bad,
            0.0,
            0.0,
            &[],
            &c,
        )
        .unwrap_err();
        assert!(e.to_string().contains("climb_rate_max"), "{e}");
        let e = fit(
            &[wp(0.0, 0.0, 0.0), wp(9.0, 0.0, 0.0), wp(0.0, 0.01, 0.0)],
            &l,
            0.0,
            0.0,
            &[],
            &c,
        )
        .unwrap_err();
        assert!(e.to_string().contains("reverses"), "{e}");
        // fixed-wing: v_min forbids a tight corner
        let fw = AdpLimits {
            v_min: 8.0,
            turn_rate_max: 0.2,
            ..l
        };
        let e = fit(
            &[wp(0.0, 0.0, 0.0), wp(10.0, 0.0, 0.0), wp(10.0, 10.0, 0.0)],
            &fw,
            8.0,
            8.0,
            &[],
            &c,
        )
        .unwrap_err();
        assert!(matches!(e, MatrixError::Infeasible(_)), "{e}");
    }

    #[test]
    fn braking_stops_on_the_path() {
        let wps = [wp(0.0, 0.0, 20.0), wp(200.0, 0.0, 20.0)];
        let l = AdpLimits::default();
        let tr = fit(&wps, &l, 0.0, 0.0, &[], &AtgConfig::default()).unwrap();
        let t = tr.time_at_s(100.0);
        let st = tr.sample(t);
        assert!((st.s - 100.0).abs() < 1e-6);
        let br = tr.braking_from(t, &l, &AtgConfig::default()).unwrap();
        let stop = br.length();
        // v²/(2a) with the horizontal budget
        let a = RESERVE * A_H * l.a_max;
        assert!(
            (stop - st.speed * st.speed / (2.0 * a)).abs() < 0.5,
            "{stop}"
        );
        assert!(measure(&br, 0.05).max_accel <= l.a_max);
        assert!(br.sample(0.0).speed > 9.0);
    }
}
