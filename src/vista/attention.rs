//! Attention: where an extra fovea should look next (issue 11, item 2).
//!
//! The log-polar fovea resolves what lies near its centre; an obstacle 30–40 m ahead and
//! a few metres off the flight line falls where a sector is 6–10 px across, so a sign
//! of 20 × 15 px covers fewer sectors than the partition's smallest region and is cut
//! only together with its background. Before any track exists there is nothing to
//! re-centre on. This module finds *candidates* in the full-resolution disparity of a
//! frame: pixels whose 3-D point lies inside the collision volume and off the ground
//! plane, binned into cells, joined into connected blobs of consistent disparity. The
//! pipeline uses them twice:
//! * as measurements ([`AttentionParams::measure`], on at 640 px and wider): where the
//!   segmentation measured nothing, a candidate is reconstructed like a region
//!   ([`measurement`]) and handed to the tracker with the regions' measurements;
//! * with `FocusParams::attend` (off), to centre an extra fovea on the nearest candidate the
//!   main fovea does not already resolve, in the next frame (the disparity of a frame is
//!   read back with its fovea, after the foveas were placed).
//!
//! # Steps
//! 1. Every `step`-th pixel in both directions with a valid disparity `d ≥ min_disparity`
//!    that is not ground (`|d − g(u, v)| > max(ground_tol_px, ground_tol_rel·g)` with the
//!    frame's ground plane `g`, when there is one) is back-projected,
//!    `Z = b·f/d, X = (u − c_x)Z/f, Y = (v − c_y)Z/f`, into the flight frame; it counts when
//!    the collision volume contains it.
//! 2. Counted samples are binned into `cell × cell` px cells; a cell is *hot* when at
//!    least `min_cell_fraction` of its samples count. Its disparity is their mean.
//! 3. Hot cells join their 8 neighbours when their disparities agree within
//!    `max(tol_px, tol_rel·d)` (d the larger); a blob of at least `min_cells` cells is a
//!    candidate at its sample-weighted centroid and mean disparity, if its area, the
//!    samples' pixels `n·step²` at the blob's range, `n·step²·(Z/f)²`, is at least
//!    `min_area_m2`.
//!
//! Candidates are returned nearest first (largest disparity). Their world points, not
//! their pixels, are kept for the next frame, so the camera's motion is accounted for.

use crate::image::Gray8;
use crate::stereo::Disparity;
use crate::vista::ground::GroundPlane;
use crate::vista::obstacles::{
    blob_ellipsoid, CameraPose, Ellipsoid, ImageBlob, ObstacleParams, StereoGeometry, Volume,
};

/// Attention parameters (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AttentionParams {
    /// Sample every `step`-th pixel along each axis (≥ 1).
    pub step: usize,
    /// Cell side (px, ≥ `step`).
    pub cell: usize,
    /// Fraction of a cell's samples inside the volume that makes it hot (0, 1].
    pub min_cell_fraction: f64,
    /// Smallest blob (cells).
    pub min_cells: usize,
    /// Smallest blob area (m²): its samples' pixel area `n·step²` times `(Z/f)²`. A blob
    /// of a few cells 8 m away (mismatches at a large disparity) is a few cm².
    pub min_area_m2: f64,
    /// Absolute disparity agreement between neighbouring cells (px).
    pub tol_px: f64,
    /// Relative disparity agreement between neighbouring cells.
    pub tol_rel: f64,
    /// Smallest disparity counted (px).
    pub min_disparity: f64,
    /// Ground test, absolute part (px).
    pub ground_tol_px: f64,
    /// Ground test, relative part.
    pub ground_tol_rel: f64,
    /// Also hand the candidates to the tracker as measurements where the segmentation
    /// measured nothing (`pipeline::vista::candidate_measurements`). Off by default.
    pub measure: bool,
}

impl Default for AttentionParams {
    fn default() -> Self {
        Self {
            step: 2,
            cell: 8,
            min_cell_fraction: 0.25,
            min_cells: 3,
            min_area_m2: 0.25,
            tol_px: 1.0,
            tol_rel: 0.15,
            min_disparity: 1.0,
            ground_tol_px: 0.6,
            ground_tol_rel: 0.08,
            measure: false,
        }
    }
}

/// One candidate obstacle.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Candidate {
    /// Centroid (pixel-index coordinates of the disparity map).
    pub pixel: (f64, f64),
    /// Mean disparity (px).
    pub disparity: f64,
    /// The centroid back-projected at that disparity (world, m).
    pub world: [f64; 3],
    /// Hot cells in the blob.
    pub cells: usize,
    /// Samples inside the volume in the blob.
    pub samples: usize,
    /// Covariance of the samples' pixel coordinates (px²).
    pub cov_uv: [[f64; 2]; 2],
    /// Variance of the samples' disparities (px²).
    pub d_var: f64,
    /// Mean intensity of the blob's cells (every sample, in the volume or not), NaN
    /// without an image.
    pub intensity: f64,
}

/// The candidates of one frame, nearest first (see the module docs).
pub fn candidates(
    disp: &Disparity,
    image: Option<&Gray8>,
    plane: Option<&GroundPlane>,
    geo: &StereoGeometry,
    pose: &CameraPose,
    volume: &Volume,
    p: &AttentionParams,
) -> Vec<Candidate> {
    let (w, h) = (disp.width, disp.height);
    let step = p.step.max(1);
    let cell = p.cell.max(step);
    let (cw, ch) = (w.div_ceil(cell), h.div_ceil(cell));
    if cw == 0 || ch == 0 || geo.f <= 0.0 || geo.baseline <= 0.0 {
        return Vec::new();
    }
    let bf = geo.bf();
    let rot = pose.R_wc();
    let c0 = pose.centre();
    let (sh, ch_) = pose.heading_deg.to_radians().sin_cos();
    // Per cell: samples looked at, samples inside, Σd, Σu, Σv, Σd², Σu², Σv², Σuv, and
    // Σ intensity over every sample.
    let mut seen = vec![0u32; cw * ch];
    let mut inside = vec![0u32; cw * ch];
    let mut sum = vec![[0.0f64; 8]; cw * ch];
    let mut isum = vec![0.0f64; cw * ch];
    let img = image.filter(|g| g.width == w && g.height == h);
    for v in (0..h).step_by(step) {
        let row = &disp.data[v * w..(v + 1) * w];
        let cy = v / cell;
        for u in (0..w).step_by(step) {
            let ci = cy * cw + u / cell;
            seen[ci] += 1;
            if let Some(g) = img {
                isum[ci] += g.data[v * w + u] as f64;
            }
            let d = row[u] as f64;
            if !(d.is_finite() && d >= p.min_disparity) {
                continue;
            }
            if let Some(g) = plane.map(|pl| pl.disparity_at(u as f64, v as f64)) {
                if g > 0.0 && (d - g).abs() <= p.ground_tol_px.max(p.ground_tol_rel * g) {
                    continue;
                }
            }
            let z = bf / d;
            let pc = geo.back_project(u as f64, v as f64, z);
            let dw = rot * pc;
            let (s, l, hh) = (dw.x * sh + dw.y * ch_, dw.x * ch_ - dw.y * sh, dw.z);
            if volume.contains(s, l, hh) {
                inside[ci] += 1;
                let a = &mut sum[ci];
                let (uf, vf) = (u as f64, v as f64);
                a[0] += d;
                a[1] += uf;
                a[2] += vf;
                a[3] += d * d;
                a[4] += uf * uf;
                a[5] += vf * vf;
                a[6] += uf * vf;
            }
        }
    }
    let hot: Vec<bool> = (0..cw * ch)
        .map(|i| {
            seen[i] > 0 && inside[i] > 0 && inside[i] as f64 >= p.min_cell_fraction * seen[i] as f64
        })
        .collect();
    let mean_d = |i: usize| sum[i][0] / inside[i] as f64;
    let mut comp = vec![usize::MAX; cw * ch];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..cw * ch {
        if !hot[start] || comp[start] != usize::MAX {
            continue;
        }
        let id = start;
        comp[start] = id;
        stack.push(start);
        let (mut cells, mut n) = (0usize, 0u64);
        let mut acc = [0.0f64; 8];
        let (mut n_all, mut i_all) = (0u64, 0.0f64);
        while let Some(i) = stack.pop() {
            cells += 1;
            n += inside[i] as u64;
            for (a, b) in acc.iter_mut().zip(sum[i].iter()) {
                *a += b;
            }
            n_all += seen[i] as u64;
            i_all += isum[i];
            let (x, y) = ((i % cw) as isize, (i / cw) as isize);
            let di = mean_d(i);
            for dy in -1..=1isize {
                for dx in -1..=1isize {
                    let (nx, ny) = (x + dx, y + dy);
                    if (dx, dy) == (0, 0)
                        || nx < 0
                        || ny < 0
                        || nx >= cw as isize
                        || ny >= ch as isize
                    {
                        continue;
                    }
                    let j = ny as usize * cw + nx as usize;
                    if !hot[j] || comp[j] != usize::MAX {
                        continue;
                    }
                    let dj = mean_d(j);
                    if (di - dj).abs() <= p.tol_px.max(p.tol_rel * di.max(dj)) {
                        comp[j] = id;
                        stack.push(j);
                    }
                }
            }
        }
        if cells < p.min_cells.max(1) {
            continue;
        }
        let nf = n as f64;
        let (d, u, v) = (acc[0] / nf, acc[1] / nf, acc[2] / nf);
        let z = bf / d;
        if (n * (step * step) as u64) as f64 * (z / geo.f).powi(2) < p.min_area_m2 {
            continue;
        }
        let pc = geo.back_project(u, v, z);
        let pw = rot * pc + c0;
        let var = |sq: f64, m: f64| (sq / nf - m * m).max(0.0);
        let cuv = acc[6] / nf - u * v;
        out.push(Candidate {
            pixel: (u, v),
            disparity: d,
            world: [pw.x, pw.y, pw.z],
            cells,
            samples: n as usize,
            cov_uv: [[var(acc[4], u), cuv], [cuv, var(acc[5], v)]],
            d_var: var(acc[3], d),
            intensity: if img.is_some() && n_all > 0 {
                i_all / n_all as f64
            } else {
                f64::NAN
            },
        });
    }
    out.sort_by(|a, b| b.disparity.total_cmp(&a.disparity));
    out
}

/// A candidate as a tracker measurement, reconstructed as
/// [`crate::vista::obstacles::reconstruct`] does a region: the image ellipse from the
/// samples' pixel covariance (semi-axes 2σ), the centre at the mean disparity, the
/// semi-axes from the ellipse at that range and the disparity spread, and the centre
/// covariance from σ_u, σ_v (at least `sigma_seg_rel` of the ellipse's extents) and
/// σ_d² = var/n + `sigma_quant`². `label` is what the measurement is called (no region has
/// it). `None` without an intensity or when degenerate.
pub fn measurement(
    c: &Candidate,
    label: u32,
    geo: &StereoGeometry,
    pose: &CameraPose,
    params: &ObstacleParams,
) -> Option<Ellipsoid> {
    if !(c.intensity.is_finite() && c.samples > 0 && c.d_var.is_finite()) {
        return None;
    }
    let blob = ImageBlob {
        label,
        centre: c.pixel,
        cov_uv: c.cov_uv,
        disparity: c.disparity,
        d_var: c.d_var,
        n: c.samples as f64,
        sigma_uv: params.sigma_uv,
        intensity: c.intensity,
    };
    blob_ellipsoid(&blob, geo, pose, params)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geo() -> StereoGeometry {
        StereoGeometry {
            f: 400.0,
            cx: 160.0,
            cy: 120.0,
            baseline: 0.3,
        }
    }

    fn pose() -> CameraPose {
        CameraPose {
            position: [0.0, 0.0, 5.0],
            heading_deg: 0.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
        }
    }

    /// The default collision volume (60 m ahead, ±3 m).
    fn volume() -> Volume {
        ObstacleParams::default().collision
    }

    /// Rows `v0..240` of columns `u0..u1` set to the ground disparity `beta·(v − 120)`.
    fn ramp(m: &mut Disparity, v0: usize, u0: usize, u1: usize, beta: f64) {
        for v in v0..240 {
            for u in u0..u1 {
                m.data[v * 320 + u] = (beta * (v as f64 - 120.0)) as f32;
            }
        }
    }

    fn map(w: usize, h: usize) -> Disparity {
        Disparity {
            width: w,
            height: h,
            data: vec![f32::INFINITY; w * h],
            confidence: vec![0.0; w * h],
        }
    }

    fn paint(m: &mut Disparity, u0: usize, v0: usize, u1: usize, v1: usize, d: f32) {
        for v in v0..v1 {
            for u in u0..u1 {
                m.data[v * m.width + u] = d;
            }
        }
    }

    #[test]
    fn finds_the_nearest_blob_inside_the_volume_and_back_projects_it() {
        let g = geo();
        let mut m = map(320, 240);
        // A 20 m obstacle (d = 6) right of centre, a 40 m one (d = 3) left of it, and one
        // at 20 m but 8 m to the side (outside the ±3 m corridor).
        paint(&mut m, 180, 100, 204, 124, 6.0);
        paint(&mut m, 136, 110, 152, 126, 3.0);
        paint(&mut m, 300, 100, 318, 124, 6.0); // u − cx = 140..158 px → 7–8 m right
        let c = candidates(
            &m,
            None,
            None,
            &g,
            &pose(),
            &volume(),
            &AttentionParams::default(),
        );
        assert_eq!(c.len(), 2, "{c:?}");
        assert!((c[0].disparity - 6.0).abs() < 1e-9 && (c[1].disparity - 3.0).abs() < 1e-9);
        let w = c[0].world;
        // Centre (191, 111) in index coordinates at 20 m: x = 31·20/400 = 1.55 m.
        assert!((w[1] - 20.0).abs() < 1e-6, "{w:?}");
        assert!((w[0] - (c[0].pixel.0 - 160.0) * 20.0 / 400.0).abs() < 1e-9);
        assert!((c[0].pixel.0 - 191.0).abs() < 1.0 && (c[0].pixel.1 - 111.0).abs() < 1.0);
        // Heading 90° (east) moves the same obstacle to +x.
        let mut p = pose();
        p.heading_deg = 90.0;
        let c = candidates(
            &m,
            None,
            None,
            &g,
            &p,
            &volume(),
            &AttentionParams::default(),
        );
        assert!((c[0].world[0] - 20.0).abs() < 1e-6, "{:?}", c[0].world);
    }

    /// A candidate as a measurement: centre at its disparity, semi-axes from its pixel
    /// spread at that range, the covariance of a region's reconstruction; no intensity
    /// (no image) means no measurement.
    #[test]
    fn a_candidate_becomes_a_measurement_like_a_region() {
        let g = geo();
        let mut m = map(320, 240);
        paint(&mut m, 180, 100, 204, 124, 6.0);
        let img = crate::image::Gray8::from_vec(320, 240, vec![90u8; 320 * 240]).unwrap();
        let pose = pose();
        let p = AttentionParams::default();
        let c = candidates(&m, Some(&img), None, &g, &pose, &volume(), &p);
        assert_eq!(c.len(), 1, "{c:?}");
        assert!((c[0].intensity - 90.0).abs() < 1e-9);
        assert!(c[0].d_var < 1e-9 && c[0].cov_uv[0][0] > 10.0 && c[0].cov_uv[1][1] > 10.0);
        let op = ObstacleParams::default();
        let e = measurement(&c[0], 7, &g, &pose, &op).expect("a measurement");
        assert_eq!(e.label, 7);
        assert_eq!(e.centre, c[0].world);
        assert!(
            (e.range - (20.0f64.powi(2) + e.centre[0].powi(2) + 0.45f64.powi(2)).sqrt()).abs()
                < 0.2
        );
        // A 24 px square at 20 m (f = 400): 1.2 m across, semi-axes 2σ of a uniform
        // spread (24/√12 px) ≈ 0.69 m.
        assert!(
            (e.axes[0] - 0.69).abs() < 0.05 && (e.axes[1] - 0.69).abs() < 0.05,
            "{:?}",
            e.axes
        );
        // The range variance is that of a quantised disparity: σ_Z = Z²/(b·f)·σ_q.
        let sz = 20.0 * 20.0 / 120.0 * op.sigma_quant;
        assert!((e.cov[1][1].sqrt() - sz).abs() < 0.05 * sz, "{:?}", e.cov);
        assert!(e.cov[0][0] > 0.0 && e.cov[2][2] > 0.0);
        // Without an image there is no intensity for the tracker's gate.
        let c = candidates(&m, None, None, &g, &pose, &volume(), &p);
        assert!(measurement(&c[0], 7, &g, &pose, &op).is_none());
    }

    #[test]
    fn ground_and_small_or_inconsistent_patches_are_not_candidates() {
        let g = geo();
        let mut m = map(320, 240);
        // Below the horizon: a plane g(v) = 0.06·(v − 120) (camera 5 m up: b/h = 0.06).
        ramp(&mut m, 121, 0, 320, 0.06);
        let plane = GroundPlane {
            a: 0.0,
            beta: 0.06,
            c: 0.0,
            cx: 160.0,
            cy: 120.0,
            normal_cam: [0.0, 1.0, 0.0],
            height: 5.0,
            tilt_deg: 0.0,
            inliers: 100,
            samples: 100,
        };
        // A patch of one cell only, and sparse mismatches (a fifth of the samples) at
        // one depth over a large area: neither is a candidate.
        paint(&mut m, 160, 60, 166, 66, 8.0);
        for v in (20..60).step_by(2) {
            for u in (40..120).step_by(2) {
                if (u / 2 + v / 2) % 5 == 0 {
                    m.data[v * 320 + u] = 6.0;
                }
            }
        }
        let p = AttentionParams::default();
        let c = candidates(&m, None, Some(&plane), &g, &pose(), &volume(), &p);
        assert!(c.is_empty(), "{c:?}");
        // The ground itself lies 5 m below the camera, outside the volume; with the plane
        // test off (a huge tolerance would hide everything) a box on it is still the only
        // candidate, and with the plane the same.
        paint(&mut m, 150, 100, 170, 125, 6.0);
        let c = candidates(&m, None, Some(&plane), &g, &pose(), &volume(), &p);
        assert_eq!(c.len(), 1, "{c:?}");
        let c2 = candidates(&m, None, None, &g, &pose(), &volume(), &p);
        assert_eq!(c2.len(), 1, "{c2:?}");
        // A ground patch that rises into the volume (camera 2 m up): the plane test
        // removes it, nothing else does.
        let mut low = pose();
        low.position[2] = 2.0;
        let mut m2 = map(320, 240);
        ramp(&mut m2, 140, 100, 220, 0.15);
        let plane2 = GroundPlane {
            beta: 0.15,
            height: 2.0,
            ..plane
        };
        assert!(!candidates(&m2, None, None, &g, &low, &volume(), &p).is_empty());
        assert!(candidates(&m2, None, Some(&plane2), &g, &low, &volume(), &p).is_empty());
        assert!((c[0].disparity - 6.0).abs() < 1e-9);
    }
}
