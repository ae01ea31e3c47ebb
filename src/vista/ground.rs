//! Ground plane from the disparity map, and the separation of ground sectors from
//! obstacle regions (issue 11, item 3).
//!
//! # Model
//! A flat ground `n·X = H` in the left camera frame (unit normal `n` pointing from the
//! camera towards the ground, height `H` of the camera above it) has, at pixel `(u, v)`,
//! the disparity
//! ```text
//! d(u, v) = (b/H)·(n_x·(u − c_x) + n_y·(v − c_y) + n_z·f) = a·(u − c_x) + β·(v − c_y) + c
//! ```
//! a plane in `(u, v, d)`. Conversely a fitted `(a, β, c)` gives `n ∝ (a, β, c/f)` and
//! `H = b / |(a, β, c/f)|`. Pitch and roll tilt that plane; they do not change its form,
//! so the fit needs no attitude. **\[choice\]** The attitude from the pose is used only to
//! *check* a candidate: rotated into the inertial frame its normal must be within
//! `max_tilt_deg` of straight down, which rejects walls, the far tree line (a plane of
//! constant disparity has a forward normal) and planes through clutter.
//!
//! # Fit **\[choice\]**
//! RANSAC over a regular subsample of the valid disparities (`step` px apart, so about
//! 80 × 60 points whatever the image size): `iterations` random triples (seeded,
//! deterministic), each checked for a downward normal and `H ≥ min_height`, scored by
//! the number of points within `max(tol_px, tol_rel·d)` of the plane; the best is refined
//! by least squares over its inliers. A plane is accepted only when its inliers reach
//! `max(min_inliers, min_inlier_fraction · valid points)`: a frame of sky, of a close
//! wall, or with the ground out of view has no ground, and then nothing is relabelled.
//!
//! # Separation
//! A sector (median disparity `d_s` at its centre `(u_s, v_s)`) is **ground** when
//! `|d_s − d(u_s, v_s)| ≤ max(sector_tol_px, sector_tol_rel·d)` and the plane is in
//! front of the camera there (`d(u_s, v_s) > 0`, i.e. below the horizon); **above** the
//! ground when `d_s` is larger than the plane's by more than that (nearer than the
//! ground it hides: something standing on it); otherwise not ground. A region of the
//! partition whose valid sectors are at least `ground_fraction` ground is a *ground
//! region*: its ground and disparity-less sectors go to one ground label, and the
//! sectors of it that stand above the ground are split off, one new label per
//! 4-connected component. A component goes to the ground instead when it has fewer than
//! `min_component` sectors, when its disparities are not at one range (under
//! `component_inliers` of them within the sector tolerance of its median: scattered
//! mismatches), or when it is nearer than any ground in view (its disparity above the
//! plane's largest over the grid) and anchored to nothing at its range — neither a
//! ground neighbour at its disparity (its foot) nor a neighbouring non-ground region of
//! that median disparity (the rest of the object): a coherent mismatch hanging in front
//! of the ground is not an object standing on it. Any other region gives its ground sectors to the ground label and keeps the
//! rest. So the lower part of a pole that the partition cut together with the ground
//! becomes a region of its own, which the obstacle stage then merges with the pole's
//! upper part (compatible disparities), and no ground sector is left inside an
//! obstacle region to drag its centre down or its extent out.

use crate::vista::obstacles::{CameraPose, SectorGrid, StereoGeometry};
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};

/// Parameters of the ground model.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroundParams {
    /// Run the ground model at all.
    pub enabled: bool,
    /// Subsample step (px); 0 = `max(2, width / 80)`.
    pub step: usize,
    /// RANSAC iterations (random point triples tried).
    pub iterations: usize,
    /// Inlier tolerance of a sample point: `max(tol_px, tol_rel·d)` (px).
    pub tol_px: f64,
    /// Relative part of the sample-point tolerance (fraction of the disparity `d`).
    pub tol_rel: f64,
    /// Smallest number of inliers that accepts a plane.
    pub min_inliers: usize,
    /// Smallest fraction of the valid sample points, as inliers, that accepts a plane
    /// (0..1).
    pub min_inlier_fraction: f64,
    /// Largest angle between the plane normal and the inertial vertical (degrees).
    pub max_tilt_deg: f64,
    /// Smallest camera height above the plane (m).
    pub min_height: f64,
    /// Tolerance of a sector: `max(sector_tol_px, sector_tol_rel·d)` (px).
    pub sector_tol_px: f64,
    /// Relative part of the sector tolerance (fraction of the disparity `d`).
    pub sector_tol_rel: f64,
    /// Fraction of a region's valid sectors that makes it a ground region.
    pub ground_fraction: f64,
    /// Smallest above-ground component split off a ground region (sectors).
    pub min_component: usize,
    /// Fraction of a component's disparities within `max(sector_tol_px,
    /// sector_tol_rel·d̃)` of its median d̃ for it to be split off (a standing object is
    /// at one range; scattered mismatches are not).
    pub component_inliers: f64,
    /// Seed of the RANSAC sampling (the fit is deterministic for a given seed).
    pub seed: u64,
}

impl Default for GroundParams {
    fn default() -> Self {
        Self {
            enabled: true,
            step: 0,
            iterations: 200,
            tol_px: 0.35,
            tol_rel: 0.04,
            min_inliers: 60,
            min_inlier_fraction: 0.15,
            max_tilt_deg: 6.0,
            min_height: 0.3,
            sector_tol_px: 0.6,
            sector_tol_rel: 0.08,
            ground_fraction: 0.5,
            min_component: 4,
            component_inliers: 0.7,
            seed: 0x6a0d,
        }
    }
}

/// A fitted ground plane: `d(u, v) = a·(u − c_x) + β·(v − c_y) + c` (pixel-index
/// coordinates of the left image).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct GroundPlane {
    /// Disparity gradient along u (px of disparity per px).
    pub a: f64,
    /// Disparity gradient along v (px of disparity per px).
    pub beta: f64,
    /// Disparity at the principal point `(c_x, c_y)` (px).
    pub c: f64,
    /// Principal point x, c_x (px).
    pub cx: f64,
    /// Principal point y, c_y (px).
    pub cy: f64,
    /// Unit normal in the camera frame (towards the ground).
    pub normal_cam: [f64; 3],
    /// Camera height above the plane (m).
    pub height: f64,
    /// Angle between the normal and the inertial vertical (degrees).
    pub tilt_deg: f64,
    /// Sample points within tolerance of the refined plane.
    pub inliers: usize,
    /// Valid sample points.
    pub samples: usize,
}

impl GroundPlane {
    /// The plane's disparity at pixel `(u, v)` (≤ 0 above the horizon).
    pub fn disparity_at(&self, u: f64, v: f64) -> f64 {
        self.a * (u - self.cx) + self.beta * (v - self.cy) + self.c
    }

    fn from_coeffs(
        a: f64,
        beta: f64,
        c: f64,
        geo: &StereoGeometry,
        pose: &CameraPose,
    ) -> Option<(Self, f64)> {
        let m = Vector3::new(a, beta, c / geo.f);
        let norm = m.norm();
        if !(norm.is_finite() && norm > 1e-12) {
            return None;
        }
        let n = m / norm;
        let height = geo.baseline / norm;
        let nw = pose.R_wc() * n;
        // The normal points from the camera to the ground: straight down is −z.
        let tilt = (-nw.z).clamp(-1.0, 1.0).acos().to_degrees();
        Some((
            Self {
                a,
                beta,
                c,
                cx: geo.cx,
                cy: geo.cy,
                normal_cam: [n.x, n.y, n.z],
                height,
                tilt_deg: tilt,
                inliers: 0,
                samples: 0,
            },
            tilt,
        ))
    }
}

/// Ground class of one sector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum SectorClass {
    /// No valid disparity.
    Unknown,
    /// On the ground plane.
    Ground,
    /// Nearer than the ground behind it: stands on or above the ground.
    Above,
    /// Neither (above the horizon, or farther than the plane).
    Other,
}

/// What the ground stage did on one frame.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct GroundResult {
    /// The fitted plane (`None`: no ground found, or the ground model is disabled).
    pub plane: Option<GroundPlane>,
    /// Label given to the ground sectors (`None`: no plane, labels unchanged).
    pub ground_label: Option<u32>,
    /// Sectors relabelled as ground.
    pub ground_sectors: usize,
    /// Above-ground sectors split off ground regions.
    pub split_sectors: usize,
    /// New regions split off ground regions.
    pub split_regions: usize,
}

fn tol(d: f64, px: f64, rel: f64) -> f64 {
    px.max(rel * d.abs())
}

fn solve3(m: &Matrix3<f64>, r: &Vector3<f64>) -> Option<Vector3<f64>> {
    m.try_inverse().map(|i| i * r)
}

/// Fits the ground plane to a `width × height` disparity map (NaN / negative = invalid).
pub fn fit(
    disparity: &[f32],
    width: usize,
    height: usize,
    geo: &StereoGeometry,
    pose: &CameraPose,
    p: &GroundParams,
) -> Option<GroundPlane> {
    if !p.enabled || width == 0 || height == 0 || disparity.len() != width * height {
        return None;
    }
    let step = if p.step > 0 {
        p.step
    } else {
        (width / 80).max(2)
    };
    let mut pts: Vec<[f64; 3]> = Vec::new();
    let mut y = step / 2;
    while y < height {
        let mut x = step / 2;
        while x < width {
            let d = disparity[y * width + x];
            if d.is_finite() && d > 0.0 {
                pts.push([x as f64 - geo.cx, y as f64 - geo.cy, d as f64]);
            }
            x += step;
        }
        y += step;
    }
    let n = pts.len();
    let need = p
        .min_inliers
        .max((p.min_inlier_fraction * n as f64).ceil() as usize);
    if n < 3 || n < need {
        return None;
    }
    let cos_max = p.max_tilt_deg.to_radians().cos();
    let ok_plane = |a: f64, b: f64, c: f64| -> bool {
        match GroundPlane::from_coeffs(a, b, c, geo, pose) {
            Some((g, _)) => {
                let nw = pose.R_wc() * Vector3::from(g.normal_cam);
                -nw.z >= cos_max && g.height >= p.min_height
            }
            None => false,
        }
    };
    let count = |a: f64, b: f64, c: f64| -> usize {
        pts.iter()
            .filter(|q| {
                let m = a * q[0] + b * q[1] + c;
                (q[2] - m).abs() <= tol(m, p.tol_px, p.tol_rel)
            })
            .count()
    };
    let mut rng = rand_pcg::Pcg64::seed_from_u64(p.seed);
    let mut best: Option<(usize, [f64; 3])> = None;
    for _ in 0..p.iterations {
        let i = rng.gen_range(0..n);
        let j = rng.gen_range(0..n);
        let k = rng.gen_range(0..n);
        if i == j || j == k || i == k {
            continue;
        }
        let m = Matrix3::new(
            pts[i][0], pts[i][1], 1.0, pts[j][0], pts[j][1], 1.0, pts[k][0], pts[k][1], 1.0,
        );
        let Some(s) = solve3(&m, &Vector3::new(pts[i][2], pts[j][2], pts[k][2])) else {
            continue;
        };
        if !ok_plane(s.x, s.y, s.z) {
            continue;
        }
        let c = count(s.x, s.y, s.z);
        if best.is_none_or(|(bc, _)| c > bc) {
            best = Some((c, [s.x, s.y, s.z]));
        }
    }
    let (_, mut coef) = best?;
    // Least-squares refinement over the inliers (twice: the inlier set moves).
    for _ in 0..2 {
        let mut ata = Matrix3::zeros();
        let mut atb = Vector3::zeros();
        let [a, b, c] = coef;
        for q in &pts {
            let m = a * q[0] + b * q[1] + c;
            if (q[2] - m).abs() <= tol(m, p.tol_px, p.tol_rel) {
                let r = Vector3::new(q[0], q[1], 1.0);
                ata += r * r.transpose();
                atb += r * q[2];
            }
        }
        match solve3(&ata, &atb) {
            Some(s) if ok_plane(s.x, s.y, s.z) => coef = [s.x, s.y, s.z],
            _ => break,
        }
    }
    let inliers = count(coef[0], coef[1], coef[2]);
    if inliers < need {
        return None;
    }
    let (mut g, _) = GroundPlane::from_coeffs(coef[0], coef[1], coef[2], geo, pose)?;
    g.inliers = inliers;
    g.samples = n;
    Some(g)
}

/// Classifies each sector against the plane (`centres` in pixel-index coordinates).
pub fn classify(
    plane: &GroundPlane,
    grid: &SectorGrid,
    disparity: &[f32],
    p: &GroundParams,
) -> Vec<SectorClass> {
    (0..grid.len())
        .map(|s| {
            let d = disparity[s] as f64;
            if !(d.is_finite() && d >= 0.0) || grid.areas[s] <= 0.0 {
                return SectorClass::Unknown;
            }
            let [u, v] = grid.centres[s];
            let g = plane.disparity_at(u as f64, v as f64);
            if g <= 0.0 {
                return SectorClass::Other;
            }
            let t = tol(g, p.sector_tol_px, p.sector_tol_rel);
            if (d - g).abs() <= t {
                SectorClass::Ground
            } else if d > g + t {
                SectorClass::Above
            } else {
                SectorClass::Other
            }
        })
        .collect()
}

/// Relabels `labels` in place (see the module docs); returns what it did.
pub fn separate(
    labels: &mut [u32],
    classes: &[SectorClass],
    disparity: &[f32],
    grid: &SectorGrid,
    plane: &GroundPlane,
    p: &GroundParams,
) -> GroundResult {
    let n = grid.len();
    let mut res = GroundResult::default();
    if labels.len() != n || classes.len() != n || disparity.len() != n || n == 0 {
        return res;
    }
    let max_label = labels.iter().copied().max().unwrap_or(0);
    let ground = max_label + 1;
    let mut next = ground + 1;
    let stats = ground_counts(labels, classes);
    let is_ground_region = |l: u32| {
        let (v, g) = stats.get(&l).copied().unwrap_or((0, 0));
        v > 0 && g as f64 >= p.ground_fraction * v as f64
    };
    let orig: Vec<u32> = labels.to_vec();
    let ctx = SeparateCtx {
        orig: &orig,
        classes,
        disparity,
        grid,
        // The nearest ground in view (largest plane disparity over the grid): an object
        // nearer than that stands on ground out of view only if it is anchored.
        d_ground_max: (0..n)
            .filter(|&s| grid.areas[s] > 0.0)
            .map(|s| plane.disparity_at(grid.centres[s][0] as f64, grid.centres[s][1] as f64))
            .fold(f64::NEG_INFINITY, f64::max),
        region_median: region_medians(&orig, disparity),
        is_ground_region: &is_ground_region,
        p,
    };
    // Above-ground sectors of ground regions: components.
    let mut seen = vec![false; n];
    for s0 in 0..n {
        let l = orig[s0];
        if !is_ground_region(l) {
            if classes[s0] == SectorClass::Ground {
                labels[s0] = ground;
                res.ground_sectors += 1;
            }
            continue;
        }
        if classes[s0] != SectorClass::Above {
            labels[s0] = ground;
            res.ground_sectors += 1;
            continue;
        }
        if seen[s0] {
            continue;
        }
        let comp = ctx.above_component(s0, &mut seen);
        if ctx.stands_apart(&comp, l) {
            for &q in &comp {
                labels[q] = next;
            }
            res.split_sectors += comp.len();
            res.split_regions += 1;
            next += 1;
        } else {
            for &q in &comp {
                labels[q] = ground;
                res.ground_sectors += 1;
            }
        }
    }
    if res.ground_sectors > 0 {
        res.ground_label = Some(ground);
    }
    res
}

/// Per region: (sectors with a valid disparity, ground sectors).
fn ground_counts(
    labels: &[u32],
    classes: &[SectorClass],
) -> std::collections::BTreeMap<u32, (usize, usize)> {
    let mut stats: std::collections::BTreeMap<u32, (usize, usize)> = Default::default();
    for (s, &l) in labels.iter().enumerate() {
        let e = stats.entry(l).or_default();
        if classes[s] != SectorClass::Unknown {
            e.0 += 1;
        }
        if classes[s] == SectorClass::Ground {
            e.1 += 1;
        }
    }
    stats
}

/// Median valid disparity per region (the upper median).
fn region_medians(labels: &[u32], disparity: &[f32]) -> std::collections::BTreeMap<u32, f64> {
    let mut per: std::collections::BTreeMap<u32, Vec<f64>> = Default::default();
    for (s, &l) in labels.iter().enumerate() {
        let d = disparity[s] as f64;
        if d.is_finite() && d >= 0.0 {
            per.entry(l).or_default().push(d);
        }
    }
    per.into_iter()
        .map(|(l, mut v)| {
            v.sort_by(|a, b| a.total_cmp(b));
            (l, v[v.len() / 2])
        })
        .collect()
}

/// What [`separate`] decides an above-ground component with.
struct SeparateCtx<'a> {
    /// The labels before the separation.
    orig: &'a [u32],
    classes: &'a [SectorClass],
    disparity: &'a [f32],
    grid: &'a SectorGrid,
    d_ground_max: f64,
    region_median: std::collections::BTreeMap<u32, f64>,
    is_ground_region: &'a dyn Fn(u32) -> bool,
    p: &'a GroundParams,
}

impl SeparateCtx<'_> {
    /// The connected above-ground sectors of `s0`'s region that hold `s0`.
    fn above_component(&self, s0: usize, seen: &mut [bool]) -> Vec<usize> {
        let l = self.orig[s0];
        let mut nb = Vec::with_capacity(4);
        let mut comp = Vec::new();
        let mut stack = vec![s0];
        seen[s0] = true;
        while let Some(q) = stack.pop() {
            comp.push(q);
            self.grid.neighbours(q, &mut nb);
            for &r in &nb {
                if !seen[r] && self.orig[r] == l && self.classes[r] == SectorClass::Above {
                    seen[r] = true;
                    stack.push(r);
                }
            }
        }
        comp
    }

    /// Whether an above-ground component of ground region `l` becomes a region of its
    /// own: large enough, mostly at one range, and standing on visible ground, joining a
    /// region at its range, or no nearer than the nearest ground in view.
    fn stands_apart(&self, comp: &[usize], l: u32) -> bool {
        let p = self.p;
        let mut d: Vec<f64> = comp.iter().map(|&q| self.disparity[q] as f64).collect();
        d.sort_by(|a, b| a.total_cmp(b));
        let med = d[d.len() / 2];
        let t = tol(med, p.sector_tol_px, p.sector_tol_rel);
        let inl = d.iter().filter(|x| (*x - med).abs() <= t).count();
        // Standing on the ground (a ground neighbour at its range: the foot) or part of
        // a neighbouring obstacle region at its range (the pole's upper part).
        let mut nb = Vec::with_capacity(4);
        let anchored = comp.iter().any(|&q| {
            self.grid.neighbours(q, &mut nb);
            nb.iter().any(|&r| {
                let dr = self.disparity[r] as f64;
                let near = dr.is_finite() && (dr - med).abs() <= t;
                let other = self.orig[r] != l && !(self.is_ground_region)(self.orig[r]);
                let region_near = other
                    && self
                        .region_median
                        .get(&self.orig[r])
                        .is_some_and(|m| (m - med).abs() <= t);
                (self.classes[r] == SectorClass::Ground && near) || region_near
            })
        });
        comp.len() >= p.min_component
            && (inl as f64) >= p.component_inliers * d.len() as f64
            && (anchored || med <= self.d_ground_max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geo() -> StereoGeometry {
        StereoGeometry {
            f: 320.0,
            cx: 159.5,
            cy: 119.5,
            baseline: 0.4,
        }
    }

    fn pose(pitch: f64, roll: f64) -> CameraPose {
        CameraPose {
            position: [0.0, 0.0, 5.0],
            heading_deg: 30.0,
            pitch_deg: pitch,
            roll_deg: roll,
        }
    }

    /// Disparity of the ground z = 0 seen from `pose`, NaN above the horizon, plus a
    /// fronto-parallel wall (an obstacle) and 10 % gross outliers.
    fn scene(pose: &CameraPose, wall: Option<(usize, usize, usize, usize, f32)>) -> Vec<f32> {
        let g = geo();
        let (w, h) = (320, 240);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
        let r = pose.R_wc();
        let c = pose.centre();
        let mut out = vec![f32::NAN; w * h];
        for y in 0..h {
            for x in 0..w {
                let ray = r * Vector3::new((x as f64 - g.cx) / g.f, (y as f64 - g.cy) / g.f, 1.0);
                if ray.z < -1e-6 {
                    // Camera-frame depth of the ground hit.
                    let t = -c.z / ray.z;
                    let z = t; // ray has unit camera-z component
                    out[y * w + x] = (g.bf() / z) as f32 + rng.gen_range(-0.15f32..0.15);
                }
                if rng.gen_bool(0.1) {
                    out[y * w + x] = rng.gen_range(0.0f32..30.0);
                }
            }
        }
        if let Some((x0, y0, x1, y1, d)) = wall {
            for y in y0..y1 {
                for x in x0..x1 {
                    out[y * w + x] = d;
                }
            }
        }
        out
    }

    #[test]
    fn fits_the_ground_under_pitch_and_roll() {
        for (pitch, roll) in [(0.0, 0.0), (-8.0, 0.0), (-5.0, 12.0), (6.0, -10.0)] {
            let ps = pose(pitch, roll);
            let d = scene(&ps, Some((140, 60, 180, 200, 9.0)));
            let g = fit(&d, 320, 240, &geo(), &ps, &GroundParams::default())
                .unwrap_or_else(|| panic!("no plane at pitch {pitch} roll {roll}"));
            assert!(
                (g.height - 5.0).abs() < 0.25,
                "height {} at {pitch}/{roll}",
                g.height
            );
            assert!(g.tilt_deg < 2.0, "tilt {} at {pitch}/{roll}", g.tilt_deg);
        }
    }

    #[test]
    fn no_ground_in_a_sky_or_wall_frame() {
        let ps = pose(0.0, 0.0);
        // Sky everywhere (no disparity) but a little noise.
        let mut d = vec![f32::NAN; 320 * 240];
        for (i, v) in d.iter_mut().enumerate() {
            if i % 37 == 0 {
                *v = (i % 29) as f32;
            }
        }
        assert!(fit(&d, 320, 240, &geo(), &ps, &GroundParams::default()).is_none());
        // A wall filling the view: constant disparity, a forward normal.
        let wall = vec![6.0f32; 320 * 240];
        assert!(fit(&wall, 320, 240, &geo(), &ps, &GroundParams::default()).is_none());
        // A ground seen with the wrong attitude (pose says 30° roll) is rejected.
        let d = scene(&pose(0.0, 0.0), None);
        assert!(fit(
            &d,
            320,
            240,
            &geo(),
            &pose(0.0, 30.0),
            &GroundParams::default()
        )
        .is_none());
    }

    #[test]
    fn separation_splits_a_pole_off_the_ground_region() {
        // A 1-ring-per-row lattice: 20 rows × 10 columns; rows 10.. are ground
        // (disparity growing downwards), a pole in column 4 from row 4 to row 14 at
        // constant disparity. The partition put the whole lower half (pole foot
        // included) in label 1, the pole top in label 0 and the sky in label 2.
        let (rows, cols) = (20usize, 10usize);
        let mut centres = Vec::new();
        for r in 0..rows {
            for w in 0..cols {
                centres.push([w as f32 * 10.0, r as f32 * 10.0]);
            }
        }
        let grid = SectorGrid {
            rings: rows,
            wedges: cols,
            centres,
            areas: vec![100.0; rows * cols],
        };
        let plane = GroundPlane {
            a: 0.0,
            beta: 0.1,
            c: -9.0,
            cx: 0.0,
            cy: 0.0,
            normal_cam: [0.0, 1.0, 0.0],
            height: 1.0,
            tilt_deg: 0.0,
            inliers: 0,
            samples: 0,
        };
        let mut disp = vec![f32::NAN; rows * cols];
        let mut labels = vec![2u32; rows * cols];
        for r in 0..rows {
            for w in 0..cols {
                let s = r * cols + w;
                if r >= 10 {
                    disp[s] = plane.disparity_at(w as f64 * 10.0, r as f64 * 10.0) as f32;
                    labels[s] = 1;
                }
                if w == 4 && (4..15).contains(&r) {
                    disp[s] = 5.0; // the ground's disparity at row 14
                    labels[s] = if r < 10 { 0 } else { 1 };
                }
            }
        }
        let p = GroundParams::default();
        let cls = classify(&plane, &grid, &disp, &p);
        assert_eq!(cls[14 * cols + 4], SectorClass::Ground, "the pole's foot");
        assert_eq!(cls[11 * cols + 4], SectorClass::Above);
        let mut l2 = labels.clone();
        let res = separate(&mut l2, &cls, &disp, &grid, &plane, &p);
        let g = res.ground_label.unwrap();
        assert_eq!(res.split_regions, 1);
        // Rows 10..14 of the pole: one new region, neither ground nor the old labels.
        let lower = l2[10 * cols + 4];
        assert!(lower != g && lower != 1 && lower != 0);
        for r in 10..14 {
            assert_eq!(l2[r * cols + 4], lower, "row {r}");
        }
        // The pole top keeps its label, the ground goes to the ground label.
        assert_eq!(l2[5 * cols + 4], 0);
        assert_eq!(l2[15 * cols + 2], g);
        assert_eq!(l2[2 * cols + 2], 2, "sky untouched");
    }
}
