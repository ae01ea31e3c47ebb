//! Where the sensor has looked: the memory behind
//! [`TrackerParams::undetected_density`](super::TrackerParams::undetected_density).
//!
//! A Poisson multi-Bernoulli (PMBM) filter keeps the intensity of targets that exist but
//! have never been detected; every frame multiplies it by `1 − P_D` wherever the field of
//! view held. [`Coverage`] stores the logarithm of that product, `Σ ln(1 − P_D,i)`, per
//! square cell of the world (the filter's world frame), so a return from a place the
//! sensor has looked at many times is unlikely to be a new landmark and one from a place
//! it has just swept in (the far edge as the vehicle advances) likely is. The engine keeps
//! the latest frames exactly (point tests) and hands older ones to the grid, whose cell
//! size then only blurs places seen long ago.

use crate::slam::FieldOfView;

/// Cell size (m) of the coverage grid.
pub const COVERAGE_CELL: f64 = 1.0;

/// Cells per side of a tile: the grid is stored as the tiles the field of view touched,
/// so its memory follows the area seen (16 KiB per 64 m × 64 m), not the bounding box of
/// the trajectory.
const TILE: i64 = 64;

/// `Σ ln(1 − P_D)` per world cell over the frames added (0 = never looked at).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Coverage {
    tiles: std::collections::HashMap<(i64, i64), Box<[f32]>>,
}

fn cell_of(v: f64) -> i64 {
    (v / COVERAGE_CELL).floor() as i64
}

impl Coverage {
    /// `Σ ln(1 − P_D)` at the world point `(x, y)` (0 where nothing was added).
    pub fn log_miss(&self, x: f64, y: f64) -> f64 {
        let (cx, cy) = (cell_of(x), cell_of(y));
        let key = (cx.div_euclid(TILE), cy.div_euclid(TILE));
        self.tiles.get(&key).map_or(0.0, |t| {
            t[(cy.rem_euclid(TILE) * TILE + cx.rem_euclid(TILE)) as usize] as f64
        })
    }

    /// Tiles held (each `TILE`² cells of 4 bytes).
    pub fn tiles(&self) -> usize {
        self.tiles.len()
    }

    /// Adds a frame seen from the world pose `pose` (`[x, y, ψ]`) with field of view
    /// `fov`: every cell whose centre lies inside it gains `ln(1 − P_D)`, with `p_d` the
    /// probability of detection at a vehicle-frame range (clamped so a P_D of 1 adds a
    /// large finite amount rather than −∞).
    pub fn add(&mut self, pose: [f64; 3], fov: &FieldOfView, p_d: impl Fn(f64) -> f64) {
        let r_max = fov.range_max;
        if !(r_max.is_finite() && r_max > 0.0) {
            return;
        }
        let (bx0, by0, bx1, by1) = (
            cell_of(pose[0] - r_max) - 1,
            cell_of(pose[1] - r_max) - 1,
            cell_of(pose[0] + r_max) + 1,
            cell_of(pose[1] + r_max) + 1,
        );
        let (s, c) = pose[2].sin_cos();
        // the sector's centre direction in the vehicle frame; inside iff the angle to it
        // is ≤ the half span, i.e. cos ≥ cos(half span) (cos falls monotonically on [0, π])
        let (sb, cb) = fov.bearing_centre.sin_cos();
        let full = fov.half_span >= std::f64::consts::PI;
        let cos_half = fov.half_span.cos();
        let (r2_min, r2_max) = (fov.range_min.max(0.0).powi(2), r_max * r_max);
        let inside = |cx: i64, cy: i64| -> Option<f64> {
            let wx = (cx as f64 + 0.5) * COVERAGE_CELL - pose[0];
            let wy = (cy as f64 + 0.5) * COVERAGE_CELL - pose[1];
            let x = c * wx + s * wy;
            let y = -s * wx + c * wy;
            let r2 = x * x + y * y;
            if r2 < r2_min || r2 > r2_max {
                return None;
            }
            let r = r2.sqrt();
            (full || x * cb + y * sb >= cos_half * r).then_some(r)
        };
        let mut cells: Vec<(usize, f32)> = Vec::new();
        for ty in by0.div_euclid(TILE)..=by1.div_euclid(TILE) {
            for tx in bx0.div_euclid(TILE)..=bx1.div_euclid(TILE) {
                let (x0, y0) = (tx * TILE, ty * TILE);
                cells.clear();
                for cy in by0.max(y0)..=by1.min(y0 + TILE - 1) {
                    for cx in bx0.max(x0)..=bx1.min(x0 + TILE - 1) {
                        if let Some(r) = inside(cx, cy) {
                            let lm = (1.0 - p_d(r)).max(1e-9).ln() as f32;
                            cells.push((((cy - y0) * TILE + cx - x0) as usize, lm));
                        }
                    }
                }
                if cells.is_empty() {
                    continue;
                }
                let t = self
                    .tiles
                    .entry((tx, ty))
                    .or_insert_with(|| vec![0.0f32; (TILE * TILE) as usize].into());
                for &(i, lm) in &cells {
                    t[i] += lm;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The grid agrees with `FieldOfView::contains` cell by cell across tiles (poses far
    /// apart, negative coordinates), keeps what earlier frames added, holds only the tiles
    /// the field of view touched, and reads 0 where nothing was added.
    #[test]
    fn coverage_matches_the_field_of_view_and_survives_growth() {
        let fovs = [
            FieldOfView::sector(0.0, 30.0, std::f64::consts::PI),
            FieldOfView::sector(2.0, 10.0, 1.0),
            FieldOfView {
                range_min: 0.5,
                range_max: 12.0,
                bearing_centre: 2.5,
                half_span: 0.6,
            },
            FieldOfView::sector(0.0, 8.0, 2.0 * std::f64::consts::PI),
        ];
        let poses = [[0.0, 0.0, 0.3], [57.3, -20.1, -2.0], [-140.0, 90.5, 3.0]];
        for fov in &fovs {
            let mut g = Coverage::default();
            for (k, p) in poses.iter().enumerate() {
                g.add(*p, fov, |_| 0.5);
                // every earlier pose's cells still hold exactly their count
                for (i, q) in poses[..=k].iter().enumerate() {
                    let (s, c) = q[2].sin_cos();
                    for dy in -40..=40 {
                        for dx in -40..=40 {
                            let wx =
                                ((q[0] / COVERAGE_CELL).floor() + dx as f64 + 0.5) * COVERAGE_CELL;
                            let wy =
                                ((q[1] / COVERAGE_CELL).floor() + dy as f64 + 0.5) * COVERAGE_CELL;
                            let expect: usize = poses[..=k]
                                .iter()
                                .filter(|p| {
                                    let (s, c) = p[2].sin_cos();
                                    let (ex, ey) = (wx - p[0], wy - p[1]);
                                    fov.contains(c * ex + s * ey, -s * ex + c * ey)
                                })
                                .count();
                            let got = g.log_miss(wx, wy) / 0.5f64.ln();
                            assert!(
                                (got - expect as f64).abs() < 1e-4,
                                "fov {fov:?} pose {i} ({s:.2},{c:.2}) cell ({wx},{wy}): {got} != {expect}"
                            );
                        }
                    }
                }
            }
            assert_eq!(g.log_miss(1e4, -1e4), 0.0);
            // 3 poses, a sector of ≤ 30 m: at most 3 × 2 × 2 tiles of 64 m, nowhere
            // near the trajectory's bounding box (200 m × 110 m)
            assert!(g.tiles() <= 12, "{} tiles", g.tiles());
        }
    }
}
