//! Blob features from the front end's connected components (SPEC 1.2 step 3).
//!
//! Each [`Component`] carries exact integer sums; here they become
//! - centres of mass (intensity-weighted and binary) in index coordinates and in metres
//!   relative to the sonar head (the pixel centroid mapped through the frame geometry),
//! - area in pixels and in m² (Σ of per-pixel cell areas; on a polar frame that is
//!   Δr·|Δθ|·Σ rᵢ, exact from Σ y),
//! - Hu's first invariant φ1 = η20 + η02 with ηpq = μpq / μ00^(1+(p+q)/2), from the binary
//!   moments on the pixel grid (`phi1_px`) and in metres (`phi1`: the pixel covariance pushed
//!   through the geometry's Jacobian at the centroid, φ1 = tr(Σ_m)/area_m²; equal to
//!   `phi1_px` for a 1 m-per-pixel grid, and independent of range on a polar frame),
//! - bounding box, mean and maximum intensity.
//!
//! Components touching the image border (the sector's first/last beam, minimum/maximum
//! range) are flagged `truncated`: their centre of mass is biased and their size / φ1 only
//! describe the visible part. [`BlobOptions::drop_border`] drops them; the CML pipeline keeps
//! them as truncated detections with inflated noise.

use crate::params::frontend::Component;
use crate::sonar::frame::Geometry;
use serde::Serialize;

/// Options of [`blob_features`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlobOptions {
    /// Drop components touching the image border (default true).
    pub drop_border: bool,
    /// Drop components smaller than this many pixels (default 1 = keep all).
    pub min_area: u64,
}

impl Default for BlobOptions {
    fn default() -> Self {
        Self {
            drop_border: true,
            min_area: 1,
        }
    }
}

/// One segmented sonar return.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Blob {
    /// 1-based number in this frame (the overlay's label).
    pub id: usize,
    /// The component's root (raster index of its first pixel).
    pub root: u32,
    /// Pixel count.
    pub area_px: u64,
    /// Footprint area (m²) from the geometry's cell sizes.
    pub area_m2: f64,
    /// Intensity-weighted centroid, index coordinates (column, row).
    pub centroid_px: [f64; 2],
    /// Binary centroid, index coordinates.
    pub centroid_bin_px: [f64; 2],
    /// Intensity-weighted centroid in the head frame (m, x forward, y left).
    pub pos: [f64; 2],
    /// Binary centroid in the head frame (m).
    pub pos_bin: [f64; 2],
    /// Range (m) and bearing (rad) of `pos`.
    pub range: f64,
    /// Bearing of `pos` (rad, + = left).
    pub bearing: f64,
    /// Hu φ1 of the binary pixel moments (dimensionless).
    pub phi1_px: f64,
    /// Hu φ1 of the binary moments in metres.
    pub phi1: f64,
    /// Spatial covariance of the blob's pixels in metres (binary), 2×2.
    pub cov_m: [[f64; 2]; 2],
    /// Mean filtered gray value over the blob.
    pub mean_intensity: f64,
    /// Brightest filtered gray value.
    pub max_intensity: u32,
    /// Inclusive bounding box [min_x, min_y, max_x, max_y] (pixels).
    pub bbox: [u32; 4],
    /// The component touches the image border (cut by the sector edge).
    pub truncated: bool,
}

/// Exact central second moments × n (n·μ20, n·μ02, n·μ11) of binary sums, in i128.
fn central_times_n(n: u64, sx: u64, sy: u64, sxx: u64, syy: u64, sxy: u64) -> (f64, f64, f64) {
    let n = n as i128;
    let (sx, sy) = (sx as i128, sy as i128);
    let m20 = n * sxx as i128 - sx * sx;
    let m02 = n * syy as i128 - sy * sy;
    let m11 = n * sxy as i128 - sx * sy;
    (m20 as f64, m02 as f64, m11 as f64)
}

/// Features of one component; `None` when the component is empty.
pub(crate) fn blob_of(c: &Component, g: &Geometry) -> Option<Blob> {
    if c.area == 0 {
        return None;
    }
    let n = c.area as f64;
    let cb = [c.sx as f64 / n, c.sy as f64 / n];
    let cw = if c.si > 0 {
        [c.six as f64 / c.si as f64, c.siy as f64 / c.si as f64]
    } else {
        cb
    };
    let (m20n, m02n, m11n) = central_times_n(c.area, c.sx, c.sy, c.sxx, c.syy, c.sxy);
    // μpq = (n·μpq)/n; η = μ / n² for p+q = 2.
    let n2 = n * n;
    let (mu20, mu02, mu11) = (m20n / n, m02n / n, m11n / n);
    let phi1_px = (mu20 + mu02) / n2;
    // Pixel covariance (per pixel) → metres.
    let cov_px = [[mu20 / n, mu11 / n], [mu11 / n, mu02 / n]];
    let j = g.jacobian(cb[0], cb[1]);
    let mut cov_m = [[0.0; 2]; 2];
    for (r, row) in cov_m.iter_mut().enumerate() {
        for (s, v) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for a in 0..2 {
                for b in 0..2 {
                    acc += j[r][a] * cov_px[a][b] * j[s][b];
                }
            }
            *v = acc;
        }
    }
    let area_m2 = match g {
        Geometry::Polar(p) => {
            // Σ rᵢ = n·(range_min + ½Δr) + Δr·Σ y
            let sum_r = n * (p.range_min + 0.5 * p.dr()) + p.dr() * c.sy as f64;
            p.dr() * p.dtheta().abs() * sum_r
        }
        Geometry::SideScan(_) => n * g.cell_area(cb[0], cb[1]),
    };
    let phi1 = if area_m2 > 0.0 {
        (cov_m[0][0] + cov_m[1][1]) / area_m2
    } else {
        0.0
    };
    let pos = g.pixel_to_head(cw[0], cw[1]);
    let pos_bin = g.pixel_to_head(cb[0], cb[1]);
    Some(Blob {
        id: 0,
        root: c.root,
        area_px: c.area,
        area_m2,
        centroid_px: cw,
        centroid_bin_px: cb,
        pos,
        pos_bin,
        range: pos[0].hypot(pos[1]),
        bearing: pos[1].atan2(pos[0]),
        phi1_px,
        phi1,
        cov_m,
        mean_intensity: c.si as f64 / n,
        max_intensity: c.max_i,
        bbox: [c.min_x, c.min_y, c.max_x, c.max_y],
        truncated: c.touches_border(g.width(), g.height()),
    })
}

/// Blob features of every kept component, numbered 1.. in the components' order.
pub fn blob_features(components: &[Component], g: &Geometry, opts: BlobOptions) -> Vec<Blob> {
    let (w, h) = (g.width(), g.height());
    components
        .iter()
        .filter(|c| c.area >= opts.min_area.max(1))
        .filter(|c| !(opts.drop_border && c.touches_border(w, h)))
        .filter_map(|c| blob_of(c, g))
        .enumerate()
        .map(|(i, mut b)| {
            b.id = i + 1;
            b
        })
        .collect()
}

/// Reference summation: the [`Component`] of a pixel list `(x, y, intensity)` in an image
/// of width `width` (root = smallest raster index). Used by tests and the simulator's
/// observation-level mode.
pub fn component_from_pixels(pixels: &[(u32, u32, u8)], width: usize) -> Component {
    let mut c = Component {
        root: u32::MAX,
        min_x: u32::MAX,
        min_y: u32::MAX,
        ..Default::default()
    };
    for &(x, y, i) in pixels {
        let (xu, yu, iu) = (x as u64, y as u64, i as u64);
        c.root = c.root.min(y * width as u32 + x);
        c.area += 1;
        c.sx += xu;
        c.sy += yu;
        c.sxx += xu * xu;
        c.syy += yu * yu;
        c.sxy += xu * yu;
        c.si += iu;
        c.six += iu * xu;
        c.siy += iu * yu;
        c.sixx += iu * xu * xu;
        c.siyy += iu * yu * yu;
        c.sixy += iu * xu * yu;
        c.min_x = c.min_x.min(x);
        c.min_y = c.min_y.min(y);
        c.max_x = c.max_x.max(x);
        c.max_y = c.max_y.max(y);
        c.max_i = c.max_i.max(i as u32);
    }
    c
}

/// CSV header of `blob_csv_row` (documented in the README, "vigil sonar segment").
pub const BLOB_CSV_HEADER: &str = "id,x_m,y_m,x_bin_m,y_bin_m,range_m,bearing_rad,area_px,area_m2,phi1,phi1_px,mean_intensity,max_intensity,col,row,col_bin,row_bin,bbox_x0,bbox_y0,bbox_x1,bbox_y1,root,truncated";

/// One CSV row for a blob, matching [`BLOB_CSV_HEADER`].
pub(crate) fn blob_csv_row(b: &Blob) -> String {
    format!(
        "{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.5},{},{:.6},{:.6},{:.6},{:.2},{},{:.3},{:.3},{:.3},{:.3},{},{},{},{},{},{}",
        b.id,
        b.pos[0],
        b.pos[1],
        b.pos_bin[0],
        b.pos_bin[1],
        b.range,
        b.bearing,
        b.area_px,
        b.area_m2,
        b.phi1,
        b.phi1_px,
        b.mean_intensity,
        b.max_intensity,
        b.centroid_px[0],
        b.centroid_px[1],
        b.centroid_bin_px[0],
        b.centroid_bin_px[1],
        b.bbox[0],
        b.bbox[1],
        b.bbox[2],
        b.bbox[3],
        b.root,
        b.truncated as u8
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sonar::frame::Polar;

    fn rect_pixels(x0: u32, y0: u32, w: u32, h: u32, i: u8) -> Vec<(u32, u32, u8)> {
        let mut v = Vec::new();
        for y in y0..y0 + h {
            for x in x0..x0 + w {
                v.push((x, y, i));
            }
        }
        v
    }

    #[test]
    fn rectangle_moments_by_hand() {
        // 3×2 block at (10..13, 20..22), 1 m per pixel.
        let g = Geometry::pixels(64, 64);
        let c = component_from_pixels(&rect_pixels(10, 20, 3, 2, 100), 64);
        let b = blob_of(&c, &g).unwrap();
        assert_eq!(b.area_px, 6);
        assert_eq!(b.centroid_bin_px, [11.0, 20.5]);
        assert_eq!(b.centroid_px, [11.0, 20.5]);
        // μ20 = 2·(1+0+1) = 4, μ02 = 3·(¼+¼) = 1.5; φ1 = (4 + 1.5)/36.
        assert!((b.phi1_px - 5.5 / 36.0).abs() < 1e-15, "{}", b.phi1_px);
        assert!(
            (b.phi1 - b.phi1_px).abs() < 1e-12,
            "metric φ1 on a unit grid equals pixel φ1"
        );
        assert!((b.area_m2 - 6.0).abs() < 1e-12);
        assert_eq!(b.bbox, [10, 20, 12, 21]);
        assert_eq!(b.root, 20 * 64 + 10);
        assert_eq!(b.mean_intensity, 100.0);
        // Side-scan pixel geometry: x = row, y = column + ½.
        assert_eq!(b.pos, [20.5, 11.5]);
    }

    #[test]
    fn intensity_weighted_centroid_by_hand() {
        // Two pixels: (5,5) with 10 and (6,5) with 30 → x̄_w = (50 + 180)/40 = 5.75.
        let c = component_from_pixels(&[(5, 5, 10), (6, 5, 30)], 32);
        let b = blob_of(&c, &Geometry::pixels(32, 32)).unwrap();
        assert_eq!(b.centroid_px, [5.75, 5.0]);
        assert_eq!(b.centroid_bin_px, [5.5, 5.0]);
        assert_eq!(b.mean_intensity, 20.0);
        assert_eq!(b.max_intensity, 30);
        // μ20 = 2·¼ = ½, μ02 = 0 → φ1 = ½ / 4.
        assert!((b.phi1_px - 0.125).abs() < 1e-15);
    }

    #[test]
    fn disc_phi1_is_near_one_over_two_pi_and_range_independent_on_polar() {
        // A metric disc of radius 0.3 m rendered into a polar frame at two ranges: pixel φ1
        // changes with range (cells widen), metric φ1 stays ≈ 1/(2π).
        let p = Polar::sector(0.0, 10.0, std::f64::consts::FRAC_PI_2, 120, 400);
        let g = Geometry::Polar(p);
        let mut phis = Vec::new();
        let mut phis_px = Vec::new();
        for &(cx, cy) in &[(3.0, 0.4), (8.0, -1.0)] {
            let mut px = Vec::new();
            for j in 0..p.range_bins as u32 {
                for i in 0..p.beams as u32 {
                    let [x, y] = g.pixel_to_head(i as f64, j as f64);
                    if (x - cx).hypot(y - cy) <= 0.3 {
                        px.push((i, j, 200));
                    }
                }
            }
            let c = component_from_pixels(&px, p.beams);
            let b = blob_of(&c, &g).unwrap();
            assert!(
                (b.pos[0] - cx).abs() < 0.03 && (b.pos[1] - cy).abs() < 0.03,
                "{:?}",
                b.pos
            );
            // Area ≈ π·0.09 within a few % (pixel discretisation).
            let a = std::f64::consts::PI * 0.09;
            assert!(
                (b.area_m2 - a).abs() / a < 0.08,
                "area {} vs {a}",
                b.area_m2
            );
            phis.push(b.phi1);
            phis_px.push(b.phi1_px);
        }
        let target = 1.0 / (2.0 * std::f64::consts::PI);
        for &f in &phis {
            assert!((f - target).abs() < 0.02, "{phis:?}");
        }
        assert!(
            (phis_px[0] - phis_px[1]).abs() > 0.02,
            "pixel φ1 is range dependent: {phis_px:?}"
        );
    }

    #[test]
    fn polar_area_is_sum_of_cell_areas() {
        let p = Polar::sector(0.5, 5.0, 1.0, 30, 90);
        let g = Geometry::Polar(p);
        let px = rect_pixels(4, 10, 5, 7, 50);
        let c = component_from_pixels(&px, 30);
        let b = blob_of(&c, &g).unwrap();
        let direct: f64 = px
            .iter()
            .map(|&(x, y, _)| g.cell_area(x as f64, y as f64))
            .sum();
        assert!(
            (b.area_m2 - direct).abs() < 1e-12,
            "{} vs {direct}",
            b.area_m2
        );
    }

    #[test]
    fn border_components_are_dropped_and_ids_renumbered() {
        let g = Geometry::pixels(16, 16);
        let cs = vec![
            component_from_pixels(&rect_pixels(0, 3, 2, 2, 9), 16), // left border
            component_from_pixels(&rect_pixels(5, 5, 2, 2, 9), 16), // inside
            component_from_pixels(&rect_pixels(14, 14, 2, 2, 9), 16), // bottom-right border
            component_from_pixels(&rect_pixels(9, 1, 1, 1, 9), 16), // inside, 1 px
        ];
        let bs = blob_features(&cs, &g, BlobOptions::default());
        assert_eq!(bs.len(), 2);
        assert_eq!((bs[0].id, bs[0].bbox[0]), (1, 5));
        assert_eq!((bs[1].id, bs[1].bbox[0]), (2, 9));
        let keep = blob_features(
            &cs,
            &g,
            BlobOptions {
                drop_border: false,
                min_area: 2,
            },
        );
        assert_eq!(keep.len(), 3);
        // kept border blobs are flagged truncated, inner ones are not
        assert_eq!(
            keep.iter().map(|b| b.truncated).collect::<Vec<_>>(),
            vec![true, false, true]
        );
        assert!(!bs[0].truncated && !bs[1].truncated);
        assert_eq!(
            blob_csv_row(&bs[0]).split(',').count(),
            BLOB_CSV_HEADER.split(',').count()
        );
    }

    #[test]
    fn large_sums_stay_exact() {
        // A 200×200 block far from the origin: naive f64 central moments lose digits, the
        // i128 path does not. μ20 of a w-wide block is h·w(w²−1)/12.
        let px = rect_pixels(30000, 30000, 200, 200, 255);
        let c = component_from_pixels(&px, 32768);
        let b = blob_of(&c, &Geometry::pixels(32768, 32768)).unwrap();
        let n = 40000.0f64;
        let mu20 = 200.0 * 200.0 * (200.0 * 200.0 - 1.0) / 12.0;
        assert!((b.phi1_px - 2.0 * mu20 / (n * n)).abs() < 1e-15);
    }
}
