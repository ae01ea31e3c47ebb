//! Obstacle detection (SPEC 2.4): boundary statistics per region, the edge-consistency
//! check, 3-D reconstruction from boundary disparity, a bounding ellipse per region with
//! its covariance, and the tracking / collision volumes along the flight path.
//!
//! # Input
//! A k-partition of a log-polar grid ([`SectorGrid`] + one label per sector) with the
//! foveated intensity and disparity per sector (NaN = no valid disparity). Sector
//! `p = ring * wedges + wedge`; neighbours are the ring and wedge neighbours (wedges wrap),
//! the same adjacency the affinity graph uses.
//!
//! # Boundary statistics
//! A region's *boundary sectors* are its sectors within `boundary_band` neighbour hops of
//! a sector of another label (band 1 = the sectors touching another region). Only their
//! disparities are used: the interior of a low-contrast region has unreliable stereo and
//! is ignored. **\[choice\]** The band is measured in sector hops, so in the log-polar grid
//! its width is proportional to the radius; a band of a few hops catches the intensity
//! edge even when the matcher's left/right check empties the outermost ring. Per region:
//! count of boundary sectors, count with a valid disparity, their median, mean and
//! variance. The variance is taken over the *inliers* — values within
//! `max(3·1.4826·MAD, 0.5 px)` of the median — so a few gross mismatches (periodic
//! texture, occlusion) do not mask a consistent edge, while the inlier fraction must
//! reach `min_inlier_fraction`. A region fails when it has fewer than
//! `min_boundary_valid` valid inlier boundary disparities, when the valid fraction is
//! below `min_valid_fraction`, when the inlier fraction is too low, or when the inlier
//! variance exceeds `max_boundary_var` (the edge-consistency check: disparity along an
//! intensity edge must vary smoothly). Band sectors whose intensity differs from the
//! region's mean by more than `max_intensity_dev` are left out: the partition can hand a
//! region a fringe of background sectors (around a small object in the fovea), and their
//! disparity is the background's. A region whose sectors fill less than `min_fill` of its
//! image ellipse (pixel area over `π·a·b`, 2σ semi-axes) is [`Verdict::Scattered`]: with
//! small partition regions an arc of the tiny sectors around the fovea centre plus a few
//! far ones can pass the boundary tests on a few mismatched disparities (issue 11: a
//! confirmed false alarm 13 m ahead on an obstacle-free flight, fill 0.05).
//!
//! # Reconstruction **\[choice\]**
//! A passing region is summarised by a 3-D ellipsoid in the camera frame:
//! * image ellipse from the area-weighted second moments of the region's sectors
//!   (semi-axes `2σ`, the bounding ellipse of a uniform ellipse);
//! * range `Z = b·f / d̃` from the median boundary disparity `d̃`; centre
//!   `X = (ū − c_x)·Z/f`, `Y = (v̄ − c_y)·Z/f`;
//! * semi-axes: the image semi-axes times `Z/f` (width, height) and a depth semi-axis from
//!   the spread of the boundary ranges (at least `min_depth_axis`);
//! * covariance of the centre by first-order propagation of `σ_u = σ_v` (centroid) and
//!   `σ_d² = var/n + σ_q²` (`σ_q`: disparity quantisation) through `(u, v, d) ↦ (X, Y, Z)`,
//!   then rotated into the inertial frame with the camera pose.
//!
//! # Volumes
//! Volumes are boxes in the *flight frame* of the current pose: `s` along the horizontal
//! heading, `l` to the right, `h` up, all relative to the camera centre. The lateral
//! half-width grows with `s` as `half_width + s·spread` (spread 0 = box, > 0 = a wedge
//! like the field of view). A region whose centroid lies inside the tracking volume is a
//! measurement for the tracker; a confirmed track inside the collision volume is a
//! collision obstacle hypothesis; the closest of those (range from the camera) is the
//! nearest collision obstacle.

#![allow(non_snake_case)]

use nalgebra::{Matrix3, Vector3};

/// Errors of the obstacle stage and the tracker.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ObstacleError {
    /// An input array does not have the length its grid implies.
    #[error("{what}: length {got}, expected {expected}")]
    Length {
        /// Which array (e.g. `"labels"`, `"sector areas"`).
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length expected (usually `rings * wedges`).
        expected: usize,
    },
    /// A parameter (or input such as the time) is out of range or not finite.
    #[error("invalid parameter {field}: {reason}")]
    Param {
        /// The parameter's name.
        field: &'static str,
        /// What is wrong with its value.
        reason: String,
    },
    /// A camera pose field is NaN or infinite.
    #[error("camera pose field {field} is not finite")]
    Pose {
        /// The field (`"x"`, `"y"`, `"z"`, `"heading_deg"`, …).
        field: &'static str,
    },
    /// A Kalman update of a track lost positive definiteness.
    #[error("track {id}: covariance is not positive definite ({what})")]
    NotPositiveDefinite {
        /// The track's id.
        id: u64,
        /// Which covariance (innovation or updated state).
        what: String,
    },
}

/// Left camera pose in the inertial frame (x east, y north, z up). Camera frame: x right,
/// y down, z forward. Heading is the compass heading (0 = north, 90 = east), pitch nose up
/// positive, roll right wing down positive.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraPose {
    /// Camera centre `[x, y, z]` in the inertial frame (m).
    pub position: [f64; 3],
    /// Compass heading (degrees, 0 = north, 90 = east).
    pub heading_deg: f64,
    /// Pitch (degrees, nose up positive).
    pub pitch_deg: f64,
    /// Roll (degrees, right wing down positive).
    pub roll_deg: f64,
}

impl CameraPose {
    /// Errors if a field is not finite.
    pub fn validate(&self) -> Result<(), ObstacleError> {
        for (i, v) in self.position.iter().enumerate() {
            if !v.is_finite() {
                return Err(ObstacleError::Pose {
                    field: ["x", "y", "z"][i],
                });
            }
        }
        for (f, v) in [
            ("heading_deg", self.heading_deg),
            ("pitch_deg", self.pitch_deg),
            ("roll_deg", self.roll_deg),
        ] {
            if !v.is_finite() {
                return Err(ObstacleError::Pose { field: f });
            }
        }
        Ok(())
    }

    /// Camera axes in the world frame: (right, down, forward).
    pub fn axes(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let (sp, cp) = self.heading_deg.to_radians().sin_cos();
        let (st, ct) = self.pitch_deg.to_radians().sin_cos();
        let (sr, cr) = self.roll_deg.to_radians().sin_cos();
        let fwd = Vector3::new(sp * ct, cp * ct, st);
        let right0 = Vector3::new(cp, -sp, 0.0);
        let down0 = fwd.cross(&right0);
        let right = right0 * cr + down0 * sr;
        let down = down0 * cr - right0 * sr;
        (
            [right.x, right.y, right.z],
            [down.x, down.y, down.z],
            [fwd.x, fwd.y, fwd.z],
        )
    }

    /// World-from-camera rotation (columns right, down, forward).
    pub fn R_wc(&self) -> Matrix3<f64> {
        let (r, d, f) = self.axes();
        Matrix3::from_columns(&[Vector3::from(r), Vector3::from(d), Vector3::from(f)])
    }

    /// Camera centre in the inertial frame (m).
    pub fn centre(&self) -> Vector3<f64> {
        Vector3::from(self.position)
    }

    /// A camera-frame point (m) in the inertial frame.
    pub fn cam_to_world(&self, pc: &Vector3<f64>) -> Vector3<f64> {
        self.R_wc() * pc + self.centre()
    }

    /// An inertial-frame point (m) in the camera frame.
    pub fn world_to_cam(&self, pw: &Vector3<f64>) -> Vector3<f64> {
        self.R_wc().transpose() * (pw - self.centre())
    }

    /// Flight-frame coordinates `(s, l, h)` of a world point: along the horizontal
    /// heading, to the right, up; relative to the camera centre.
    pub fn flight_frame(&self, pw: &Vector3<f64>) -> (f64, f64, f64) {
        let (sp, cp) = self.heading_deg.to_radians().sin_cos();
        let d = pw - self.centre();
        (d.x * sp + d.y * cp, d.x * cp - d.y * sp, d.z)
    }
}

/// Pinhole intrinsics of the rectified left image and the stereo baseline.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StereoGeometry {
    /// Focal length (pixels).
    pub f: f64,
    /// Principal point, column (pixels).
    pub cx: f64,
    /// Principal point, row (pixels).
    pub cy: f64,
    /// Baseline (m).
    pub baseline: f64,
}

impl StereoGeometry {
    /// Baseline times focal length `b·f` (m·px): range = `bf / disparity`.
    pub fn bf(&self) -> f64 {
        self.f * self.baseline
    }
    /// Range resolution Δr(r) = r²/(b·f).
    pub fn delta_r(&self, r: f64) -> f64 {
        r * r / self.bf()
    }
    /// Projects a camera-frame point to pixels.
    pub fn project(&self, pc: &Vector3<f64>) -> Option<(f64, f64)> {
        if pc.z <= 1e-6 {
            return None;
        }
        Some((
            self.f * pc.x / pc.z + self.cx,
            self.f * pc.y / pc.z + self.cy,
        ))
    }
    /// The camera-frame point at depth `z` behind pixel `(u, v)` (the inverse of
    /// [`Self::project`]).
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) * z / self.f, (v - self.cy) * z / self.f, z)
    }
    fn validate(&self) -> Result<(), ObstacleError> {
        for (field, v) in [
            ("f", self.f),
            ("baseline", self.baseline),
            ("cx", self.cx.abs() + 1.0),
            ("cy", self.cy.abs() + 1.0),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ObstacleError::Param {
                    field,
                    reason: format!("must be finite and > 0, got {v}"),
                });
            }
        }
        Ok(())
    }
}

/// Log-polar sector layout: image centroid and pixel area of each sector.
#[derive(Clone, Debug, PartialEq)]
pub struct SectorGrid {
    /// Number of rings (radial direction).
    pub rings: usize,
    /// Number of wedges per ring (angular direction; they wrap).
    pub wedges: usize,
    /// Sector centroid `(u, v)` in left-image pixels, `rings * wedges` long.
    pub centres: Vec<[f32; 2]>,
    /// Pixels mapped to each sector (0 = sector outside the image).
    pub areas: Vec<f32>,
}

impl SectorGrid {
    /// Number of sectors, `rings * wedges`.
    pub fn len(&self) -> usize {
        self.rings * self.wedges
    }
    /// Whether the grid has no sector.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Neighbours of sector `p` (ring and wedge neighbours; wedges wrap).
    pub fn neighbours(&self, p: usize, out: &mut Vec<usize>) {
        out.clear();
        let (r, w) = (p / self.wedges, p % self.wedges);
        if self.wedges > 1 {
            out.push(r * self.wedges + (w + 1) % self.wedges);
            if self.wedges > 2 {
                out.push(r * self.wedges + (w + self.wedges - 1) % self.wedges);
            }
        }
        if r > 0 {
            out.push(p - self.wedges);
        }
        if r + 1 < self.rings {
            out.push(p + self.wedges);
        }
    }
    fn check(&self) -> Result<(), ObstacleError> {
        let n = self.len();
        if n == 0 {
            return Err(ObstacleError::Param {
                field: "rings/wedges",
                reason: "empty grid".into(),
            });
        }
        if self.centres.len() != n {
            return Err(ObstacleError::Length {
                what: "sector centres",
                got: self.centres.len(),
                expected: n,
            });
        }
        if self.areas.len() != n {
            return Err(ObstacleError::Length {
                what: "sector areas",
                got: self.areas.len(),
                expected: n,
            });
        }
        Ok(())
    }
}

/// One foveated, segmented frame: what the obstacle stage consumes.
#[derive(Clone, Copy, Debug)]
pub struct SegmentedFrame<'a> {
    /// The sector layout; the per-sector slices are `grid.len()` long.
    pub grid: &'a SectorGrid,
    /// Region label per sector.
    pub labels: &'a [u32],
    /// Median intensity per sector.
    pub intensity: &'a [f32],
    /// Median valid disparity per sector (pixels), NaN where none.
    pub disparity: &'a [f32],
}

/// A flight-frame box (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Volume {
    /// Along-track range `[s_min, s_max]` (m): near end.
    pub s_min: f64,
    /// Far end of the along-track range (m).
    pub s_max: f64,
    /// Lateral half-width at `s = 0` (m).
    pub half_width: f64,
    /// Growth of the lateral half-width per metre of `s` (m/m; 0 = box).
    pub spread: f64,
    /// Vertical extent relative to the camera (m): `[h_min, h_max]`; lower end.
    pub h_min: f64,
    /// Upper end of the vertical extent (m).
    pub h_max: f64,
}

impl Volume {
    /// Whether the flight-frame point `(s, l, h)` lies inside.
    pub fn contains(&self, s: f64, l: f64, h: f64) -> bool {
        s >= self.s_min
            && s <= self.s_max
            && l.abs() <= self.half_width + s.max(0.0) * self.spread
            && h >= self.h_min
            && h <= self.h_max
    }
    /// Whether a box of half extents `ext = (along, lateral, vertical)` centred on the
    /// flight-frame point `(s, l, h)` reaches into the volume (the centre's along-track
    /// range still has to lie inside `[s_min, s_max]`).
    pub fn reaches(&self, s: f64, l: f64, h: f64, ext: [f64; 3]) -> bool {
        let e = |v: f64| if v.is_finite() { v.max(0.0) } else { 0.0 };
        let (_, el, eh) = (e(ext[0]), e(ext[1]), e(ext[2]));
        s >= self.s_min
            && s <= self.s_max
            && (l.abs() - el).max(0.0) <= self.half_width + s.max(0.0) * self.spread
            && h + eh >= self.h_min
            && h - eh <= self.h_max
    }
    fn validate(&self, field: &'static str) -> Result<(), ObstacleError> {
        let ok = [
            self.s_min,
            self.s_max,
            self.half_width,
            self.spread,
            self.h_min,
            self.h_max,
        ]
        .iter()
        .all(|v| v.is_finite())
            && self.s_min < self.s_max
            && self.h_min < self.h_max
            && self.half_width >= 0.0
            && self.spread >= 0.0;
        if ok {
            Ok(())
        } else {
            Err(ObstacleError::Param {
                field,
                reason: format!("not a valid volume: {self:?}"),
            })
        }
    }
}

/// Parameters of the obstacle stage.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObstacleParams {
    /// Width of the boundary band (sector hops, ≥ 1).
    pub boundary_band: usize,
    /// Fewest valid boundary disparities for a region to be reconstructed.
    pub min_boundary_valid: usize,
    /// Lowest fraction of the valid boundary disparities that are inliers.
    pub min_inlier_fraction: f64,
    /// Boundary sectors whose intensity differs from the region's mean by more than this
    /// (gray levels) are mis-segmented background and left out of the statistics.
    pub max_intensity_dev: f64,
    /// Lowest fraction of boundary sectors with a valid disparity.
    pub min_valid_fraction: f64,
    /// Edge-consistency threshold: largest boundary disparity variance (px²).
    pub max_boundary_var: f64,
    /// Smallest boundary disparity accepted (px); below it the range is unbounded.
    pub min_disparity: f64,
    /// Regions larger than this fraction of the grid's sectors are background.
    pub max_region_fraction: f64,
    /// Adjacent passing regions whose boundary disparities differ by at most
    /// `max(merge_tol, 0.15·d)` px are merged into one obstacle (0 = never).
    pub merge_tol: f64,
    /// Smallest image thickness (twice the minor semi-axis of the image ellipse, px) of a
    /// region. A region thinner than the matcher's block lies entirely inside the band
    /// where block matching copies the disparity of the nearer neighbour (foreground
    /// fattening), so its disparity is not its own. The pipeline sets it to the SAD block.
    pub min_thickness_px: f64,
    /// Disparity quantisation σ_q (px) added to the disparity variance.
    pub sigma_quant: f64,
    /// Lower bound on the centroid σ in pixels.
    pub sigma_uv: f64,
    /// Centroid σ along each image axis as a fraction of the region's image semi-axis
    /// along it (segmentation uncertainty; 0 = none).
    pub sigma_seg_rel: f64,
    /// Smallest depth semi-axis (m).
    pub min_depth_axis: f64,
    /// Smallest part (sectors) an edge-inconsistent region is split into by disparity
    /// (0 = never split; see [`Detections::labels`]).
    pub split_min_sectors: usize,
    /// Smallest image area (px²) of such a part: block matching gives a patch of a few
    /// blocks a consistent but arbitrary disparity where the texture is weak (the
    /// horizon), so a part must span several blocks.
    pub split_min_area_px: f64,
    /// Disparity step (px) that still joins two neighbouring sectors in that split (at
    /// least 10 % of the disparity).
    pub split_tol: f64,
    /// Also split regions that pass the boundary tests by disparity: their boundary can
    /// be the background around an obstacle the partition put inside them (a plain sign
    /// panel of the same brightness as the building behind it). Off by default.
    #[serde(default)]
    pub split_far: bool,
    /// With `split_far`: only regions at least this far (m, from their median
    /// disparity) are split; 0 = every range (the default, and what a parameter file
    /// without the key gets).
    #[serde(default)]
    pub split_far_range: f64,
    /// Smallest fill of a region's image ellipse: its pixel area over `π·a·b` (a, b: the
    /// 2σ semi-axes of its second moments; about 1 for a solid ellipse or rectangle). A
    /// region of scattered sectors (an arc of tiny sectors around the fovea centre with a
    /// few far ones) is not one surface (0 = no test; `VistaParams::for_width` sets 0.15
    /// at 640 px and wider, with its smaller partition regions).
    pub min_fill: f64,
    /// Smallest cross-section `π·w·h` (m², w and h the measurement's lateral and vertical
    /// semi-axes) of a region measurement ([`Verdict::TooSmall`]; 0 = no test). Block
    /// matching gives a weakly textured patch a block or two across (the horizon, the sky
    /// near the fovea centre) a consistent but arbitrary disparity; where that disparity
    /// is large the patch becomes an obstacle of a few centimetres a few metres ahead,
    /// which two such patches in successive frames can confirm. In pixels the floor grows
    /// with the disparity squared, so far obstacles (a few pixels across) are not touched.
    /// Default 0.1 m² (a 32 cm square; the thinnest obstacles measured in the acceptance
    /// suite, a 6 cm sign post over its 2 m, are 0.14 m²). A parameter file without the
    /// key gets the default, not 0.
    #[serde(default = "default_min_area_m2")]
    pub min_area_m2: f64,
    /// Fraction of a track's semi-axes that may reach into the collision volume for it to
    /// be a collision obstacle (0: its centre must lie inside; 1: any part of its
    /// ellipsoid's bounding box, as the evaluation's truth boxes).
    pub collision_extent: f64,
    /// The same fraction for the vertical semi-axis alone (the larger of the two counts):
    /// a ground-standing pole or mast is measured on the part of it in view, whose centre
    /// can lie below the volume while its top reaches into it (issue 11). Default 1 (a
    /// track whose box reaches the volume's height band is a collision obstacle, the rule
    /// the evaluation applies to the truth boxes); 0 = the centre's height must lie in the
    /// band. A parameter file without the key gets the default, not 0.
    #[serde(default = "default_collision_extent_vertical")]
    pub collision_extent_vertical: f64,
    /// Regions whose centroid lies inside are measurements for the tracker; tracks that
    /// leave it are destroyed.
    pub tracking: Volume,
    /// Confirmed tracks reaching into it are collision obstacles.
    pub collision: Volume,
}

fn default_min_area_m2() -> f64 {
    0.1
}

fn default_collision_extent_vertical() -> f64 {
    1.0
}

impl Default for ObstacleParams {
    fn default() -> Self {
        Self {
            boundary_band: 3,
            min_boundary_valid: 4,
            min_inlier_fraction: 0.6,
            max_intensity_dev: 25.0,
            min_valid_fraction: 0.15,
            max_boundary_var: 1.0,
            min_disparity: 1.5,
            max_region_fraction: 0.75,
            min_thickness_px: 0.0,
            merge_tol: 0.75,
            sigma_quant: 0.35,
            sigma_uv: 1.0,
            sigma_seg_rel: 0.25,
            min_depth_axis: 0.25,
            collision_extent: 0.0,
            collision_extent_vertical: default_collision_extent_vertical(),
            min_fill: 0.0,
            min_area_m2: default_min_area_m2(),
            split_min_sectors: 8,
            split_min_area_px: 400.0,
            split_tol: 0.5,
            split_far: false,
            split_far_range: 0.0,
            tracking: Volume {
                s_min: 2.0,
                s_max: 80.0,
                half_width: 5.0,
                spread: 0.6,
                h_min: -30.0,
                h_max: 30.0,
            },
            collision: Volume {
                s_min: 2.0,
                s_max: 60.0,
                half_width: 3.0,
                spread: 0.0,
                h_min: -3.0,
                h_max: 3.0,
            },
        }
    }
}

impl ObstacleParams {
    /// Checks the fractions, thresholds and both volumes are in range; the error names
    /// the field.
    pub fn validate(&self) -> Result<(), ObstacleError> {
        let chk = |field: &'static str, ok: bool, v: f64| {
            if ok {
                Ok(())
            } else {
                Err(ObstacleError::Param {
                    field,
                    reason: format!("out of range: {v}"),
                })
            }
        };
        chk(
            "min_valid_fraction",
            (0.0..=1.0).contains(&self.min_valid_fraction),
            self.min_valid_fraction,
        )?;
        chk(
            "boundary_band",
            self.boundary_band >= 1,
            self.boundary_band as f64,
        )?;
        chk(
            "min_inlier_fraction",
            (0.0..=1.0).contains(&self.min_inlier_fraction),
            self.min_inlier_fraction,
        )?;
        chk(
            "merge_tol",
            self.merge_tol >= 0.0 && self.merge_tol.is_finite(),
            self.merge_tol,
        )?;
        chk(
            "min_area_m2",
            self.min_area_m2 >= 0.0 && self.min_area_m2.is_finite(),
            self.min_area_m2,
        )?;
        chk(
            "min_thickness_px",
            self.min_thickness_px >= 0.0 && self.min_thickness_px.is_finite(),
            self.min_thickness_px,
        )?;
        chk(
            "max_intensity_dev",
            self.max_intensity_dev > 0.0,
            self.max_intensity_dev,
        )?;
        chk(
            "max_boundary_var",
            self.max_boundary_var >= 0.0,
            self.max_boundary_var,
        )?;
        chk(
            "min_disparity",
            self.min_disparity > 0.0 && self.min_disparity.is_finite(),
            self.min_disparity,
        )?;
        chk(
            "max_region_fraction",
            self.max_region_fraction > 0.0 && self.max_region_fraction <= 1.0,
            self.max_region_fraction,
        )?;
        chk(
            "sigma_quant",
            self.sigma_quant > 0.0 && self.sigma_quant.is_finite(),
            self.sigma_quant,
        )?;
        chk(
            "sigma_uv",
            self.sigma_uv > 0.0 && self.sigma_uv.is_finite(),
            self.sigma_uv,
        )?;
        chk(
            "sigma_seg_rel",
            self.sigma_seg_rel >= 0.0 && self.sigma_seg_rel.is_finite(),
            self.sigma_seg_rel,
        )?;
        chk(
            "collision_extent",
            (0.0..=1.0).contains(&self.collision_extent),
            self.collision_extent,
        )?;
        chk(
            "collision_extent_vertical",
            (0.0..=1.0).contains(&self.collision_extent_vertical),
            self.collision_extent_vertical,
        )?;
        chk(
            "min_fill",
            (0.0..=1.0).contains(&self.min_fill),
            self.min_fill,
        )?;
        chk(
            "split_min_area_px",
            self.split_min_area_px >= 0.0 && self.split_min_area_px.is_finite(),
            self.split_min_area_px,
        )?;
        chk(
            "split_tol",
            self.split_tol >= 0.0 && self.split_tol.is_finite(),
            self.split_tol,
        )?;
        chk(
            "split_far_range",
            self.split_far_range >= 0.0 && self.split_far_range.is_finite(),
            self.split_far_range,
        )?;
        chk(
            "min_depth_axis",
            self.min_depth_axis > 0.0 && self.min_depth_axis.is_finite(),
            self.min_depth_axis,
        )?;
        self.tracking.validate("tracking")?;
        self.collision.validate("collision")
    }
}

/// Why a region was not turned into a measurement.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Reconstructed and inside the tracking volume.
    Measurement,
    /// Too few valid boundary disparities.
    FewBoundary,
    /// Boundary disparity variance above the threshold (edge consistency violated).
    EdgeInconsistent,
    /// Boundary disparity below `min_disparity` (too far).
    TooFar,
    /// Region covers too much of the grid (background).
    TooLarge,
    /// Region thinner than the matcher's block (its disparity is a neighbour's).
    TooThin,
    /// Region whose sectors fill less than `min_fill` of its image ellipse.
    Scattered,
    /// Reconstructed region whose ellipse (`π·w·h` of its semi-axes) is smaller than
    /// `min_area_m2`: near the camera a patch of weak texture a block or two across takes
    /// an arbitrary large disparity, which makes it a tiny near object.
    TooSmall,
    /// Centroid outside the tracking volume.
    OutsideTracking,
    /// The ground label of the ground stage ([`crate::vista::ground`]).
    Ground,
    /// Background (sky, a tree line) whose boundary disparity is that of the nearer
    /// region it touches (foreground fattening), not its own.
    Background,
}

/// Boundary statistics of one region.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BoundaryStats {
    /// The region's label.
    pub label: u32,
    /// Sectors carrying the label.
    pub sectors: usize,
    /// Boundary-band sectors used (inside the image, intensity within
    /// `max_intensity_dev` of the region's mean).
    pub boundary: usize,
    /// Of those, the sectors with a valid (finite, ≥ 0) disparity.
    pub boundary_valid: usize,
    /// Valid boundary disparities within the inlier band around the median.
    pub boundary_inliers: usize,
    /// Median of the valid boundary disparities; mean and variance of the inliers (NaN
    /// when none).
    pub d_median: f64,
    /// Mean of the inlier boundary disparities (px; NaN when none).
    pub d_mean: f64,
    /// Variance of the inlier boundary disparities (px²; NaN when none).
    pub d_var: f64,
    /// Area-weighted mean intensity over the whole region.
    pub intensity: f64,
    /// Area-weighted image centroid, column (pixels).
    pub u: f64,
    /// Area-weighted image centroid, row (pixels).
    pub v: f64,
    /// Area-weighted central second moments of `(u, v)` (px²).
    pub cov_uv: [[f64; 2]; 2],
    /// Pixel area of the region (sum of its sector areas, px²).
    pub area: f64,
    /// What became of the region.
    pub verdict: Verdict,
}

/// A reconstructed region: the measurement the tracker consumes.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Ellipsoid {
    /// Label of the region it reconstructs.
    pub label: u32,
    /// Centre in the inertial frame (m).
    pub centre: [f64; 3],
    /// Covariance of the centre, inertial frame (m²).
    pub cov: [[f64; 3]; 3],
    /// Semi-axes (m): width (camera x), height (camera y), depth (camera z).
    pub axes: [f64; 3],
    /// Range of the centre from the camera (m).
    pub range: f64,
    /// The boundary disparity the range comes from (px).
    pub disparity: f64,
    /// Area-weighted mean intensity of the region (gray levels).
    pub intensity: f64,
    /// Image ellipse: centre, semi-axes (pixels) and angle (radians).
    pub image: [f64; 5],
}

/// Boundary statistics of every region of a frame, in ascending label order.
pub fn region_stats(
    frame: &SegmentedFrame<'_>,
    params: &ObstacleParams,
) -> Result<Vec<BoundaryStats>, ObstacleError> {
    region_stats_with(frame, params, frame.labels)
}

/// As [`region_stats`]; the band's intensity test compares each sector with the mean of
/// its region under `intensity_labels` (the labelling before a merge).
fn region_stats_with(
    frame: &SegmentedFrame<'_>,
    params: &ObstacleParams,
    intensity_labels: &[u32],
) -> Result<Vec<BoundaryStats>, ObstacleError> {
    check_frame(frame)?;
    let grid = frame.grid;
    let n = grid.len();
    let labels = sorted_labels(frame.labels);
    let idx = |l: u32| labels.binary_search(&l).unwrap_or(0);
    let mut acc = region_moments(frame, &labels);
    let depth = band_depth(grid, frame.labels, params.boundary_band, |p, q| {
        frame.labels[q] != frame.labels[p]
    });
    let mean_i = mean_intensity_of(frame, intensity_labels);
    for (p, &dp) in depth.iter().enumerate() {
        if dp == u32::MAX || grid.areas[p] <= 0.0 {
            continue;
        }
        let ip = frame.intensity[p] as f64;
        let mi = mean_i(p);
        if !(ip.is_finite() && (ip - mi).abs() <= params.max_intensity_dev) {
            continue;
        }
        let a = &mut acc[idx(frame.labels[p])];
        a.boundary += 1;
        let d = frame.disparity[p] as f64;
        if d.is_finite() && d >= 0.0 {
            a.d.push(d);
        }
    }
    Ok(acc
        .into_iter()
        .enumerate()
        .map(|(li, a)| a.into_stats(labels[li], n, params))
        .collect())
}

/// Errors unless the frame's per-sector arrays match its grid.
fn check_frame(frame: &SegmentedFrame<'_>) -> Result<(), ObstacleError> {
    frame.grid.check()?;
    let n = frame.grid.len();
    for (what, len) in [
        ("labels", frame.labels.len()),
        ("intensity", frame.intensity.len()),
        ("disparity", frame.disparity.len()),
    ] {
        if len != n {
            return Err(ObstacleError::Length {
                what,
                got: len,
                expected: n,
            });
        }
    }
    Ok(())
}

/// The distinct labels, ascending.
fn sorted_labels(labels: &[u32]) -> Vec<u32> {
    let mut l = labels.to_vec();
    l.sort_unstable();
    l.dedup();
    l
}

/// Per-region accumulator of [`region_stats_with`].
#[derive(Default, Clone)]
struct RegionAcc {
    sectors: usize,
    boundary: usize,
    /// Valid boundary disparities.
    d: Vec<f64>,
    w: f64,
    i: f64,
    u: f64,
    v: f64,
    uu: f64,
    uv: f64,
    vv: f64,
}

/// Sector counts and area-weighted intensity and image moments per region (`labels`:
/// the sorted distinct labels).
fn region_moments(frame: &SegmentedFrame<'_>, labels: &[u32]) -> Vec<RegionAcc> {
    let grid = frame.grid;
    let mut acc = vec![RegionAcc::default(); labels.len()];
    for p in 0..grid.len() {
        let a = &mut acc[labels.binary_search(&frame.labels[p]).unwrap_or(0)];
        a.sectors += 1;
        let w = grid.areas[p] as f64;
        if w > 0.0 {
            let [u, v] = grid.centres[p];
            let (u, v) = (u as f64, v as f64);
            let ip = frame.intensity[p] as f64;
            a.w += w;
            if ip.is_finite() {
                a.i += w * ip;
            }
            a.u += w * u;
            a.v += w * v;
            a.uu += w * u * u;
            a.uv += w * u * v;
            a.vv += w * v * v;
        }
    }
    acc
}

/// Hop distance of each sector from the sectors `seed(p, q)` marks (`p` with a neighbour
/// `q`), by a multi-source BFS inside each label up to `band` hops (`u32::MAX` beyond).
fn band_depth(
    grid: &SectorGrid,
    labels: &[u32],
    band: usize,
    seed: impl Fn(usize, usize) -> bool,
) -> Vec<u32> {
    let n = grid.len();
    let mut depth = vec![u32::MAX; n];
    let mut queue = std::collections::VecDeque::new();
    let mut nb = Vec::with_capacity(4);
    for (p, dp) in depth.iter_mut().enumerate() {
        grid.neighbours(p, &mut nb);
        if nb.iter().any(|&q| seed(p, q)) {
            *dp = 0;
            queue.push_back(p);
        }
    }
    let band = band.max(1) as u32;
    while let Some(p) = queue.pop_front() {
        if depth[p] + 1 >= band {
            continue;
        }
        grid.neighbours(p, &mut nb);
        for &q in &nb {
            if labels[q] == labels[p] && depth[q] == u32::MAX {
                depth[q] = depth[p] + 1;
                queue.push_back(q);
            }
        }
    }
    depth
}

/// The area-weighted mean intensity of the region of `intensity_labels` holding each
/// sector (for the band's mis-segmentation test).
fn mean_intensity_of<'a>(
    frame: &SegmentedFrame<'_>,
    intensity_labels: &'a [u32],
) -> impl Fn(usize) -> f64 + 'a {
    let grid = frame.grid;
    let ilabels = sorted_labels(intensity_labels);
    let mut isum = vec![(0.0f64, 0.0f64); ilabels.len()];
    for p in 0..grid.len() {
        let (w, ip) = (grid.areas[p] as f64, frame.intensity[p] as f64);
        if w > 0.0 && ip.is_finite() {
            let e = &mut isum[ilabels.binary_search(&intensity_labels[p]).unwrap_or(0)];
            e.0 += w * ip;
            e.1 += w;
        }
    }
    let mean_i: Vec<f64> = isum.iter().map(|(s, w)| s / w.max(1e-12)).collect();
    move |p| mean_i[ilabels.binary_search(&intensity_labels[p]).unwrap_or(0)]
}

/// Median of the values, and mean, variance and count of the inliers within
/// `max(3·1.4826·MAD, 0.5)` of it (NaN and 0 when there are none).
fn robust_stats(mut d: Vec<f64>) -> (f64, f64, f64, usize) {
    if d.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN, 0);
    }
    d.sort_by(|x, y| x.total_cmp(y));
    let med = median_sorted(&d);
    let mut dev: Vec<f64> = d.iter().map(|x| (x - med).abs()).collect();
    dev.sort_by(|x, y| x.total_cmp(y));
    let mad = median_sorted(&dev);
    let tol = (3.0 * 1.4826 * mad).max(0.5);
    let inl: Vec<f64> = d
        .iter()
        .copied()
        .filter(|x| (x - med).abs() <= tol)
        .collect();
    let ni = inl.len();
    let mean = inl.iter().sum::<f64>() / ni.max(1) as f64;
    let var = inl.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / ni.max(1) as f64;
    (med, mean, var, ni)
}

impl RegionAcc {
    /// The region's statistics and verdict (`n`: sectors in the grid).
    fn into_stats(self, label: u32, n: usize, params: &ObstacleParams) -> BoundaryStats {
        let nv = self.d.len();
        let (med, mean, var, ni) = robust_stats(self.d);
        let w = self.w.max(1e-12);
        let (u, v) = (self.u / w, self.v / w);
        let cov_uv = [
            [self.uu / w - u * u, self.uv / w - u * v],
            [self.uv / w - u * v, self.vv / w - v * v],
        ];
        let (s1, s2, _) = crate::geometry::cov_axes(cov_uv);
        let thickness = 4.0 * s2;
        let fill = self.w / (std::f64::consts::PI * (2.0 * s1) * (2.0 * s2)).max(1e-12);
        let verdict = if (self.sectors as f64) > params.max_region_fraction * n as f64 {
            Verdict::TooLarge
        } else if thickness < params.min_thickness_px {
            Verdict::TooThin
        } else if fill < params.min_fill {
            Verdict::Scattered
        } else if ni < params.min_boundary_valid
            || (nv as f64) < params.min_valid_fraction * self.boundary as f64
            || (ni as f64) < params.min_inlier_fraction * nv as f64
        {
            Verdict::FewBoundary
        } else if var > params.max_boundary_var {
            Verdict::EdgeInconsistent
        } else if med < params.min_disparity {
            Verdict::TooFar
        } else {
            Verdict::Measurement
        };
        BoundaryStats {
            label,
            sectors: self.sectors,
            boundary: self.boundary,
            boundary_valid: nv,
            boundary_inliers: ni,
            d_median: med,
            d_mean: mean,
            d_var: var,
            intensity: self.i / w,
            u,
            v,
            cov_uv,
            area: self.w,
            verdict,
        }
    }
}

fn median_sorted(d: &[f64]) -> f64 {
    let n = d.len();
    if n % 2 == 1 {
        d[n / 2]
    } else {
        0.5 * (d[n / 2 - 1] + d[n / 2])
    }
}

/// Reconstructs a region that passed the boundary tests as an ellipsoid in the inertial
/// frame. Returns `None` when the reconstruction is degenerate.
pub fn reconstruct(
    st: &BoundaryStats,
    geo: &StereoGeometry,
    pose: &CameraPose,
    params: &ObstacleParams,
) -> Option<Ellipsoid> {
    if st.area.is_nan() || st.area <= 0.0 {
        return None;
    }
    let n = st.boundary_inliers.max(1) as f64;
    let d_var = if st.d_var.is_finite() { st.d_var } else { 0.0 };
    let sig_uv = params.sigma_uv.max((st.area / n).sqrt() * 0.25);
    let blob = ImageBlob {
        label: st.label,
        centre: (st.u, st.v),
        cov_uv: st.cov_uv,
        disparity: st.d_median,
        d_var,
        n,
        sigma_uv: sig_uv,
        intensity: st.intensity,
    };
    blob_ellipsoid(&blob, geo, pose, params)
}

/// What [`blob_ellipsoid`] reconstructs: an image region (or a disparity blob,
/// `vista::attention`) by its pixel moments and disparity statistics.
pub(crate) struct ImageBlob {
    /// The label the ellipsoid carries.
    pub label: u32,
    /// Centroid (pixel-index coordinates).
    pub centre: (f64, f64),
    /// Pixel covariance (px²).
    pub cov_uv: [[f64; 2]; 2],
    /// Disparity of the centre (px).
    pub disparity: f64,
    /// Variance of the disparities it comes from (px², finite).
    pub d_var: f64,
    /// How many disparities that variance is over.
    pub n: f64,
    /// Floor of the centroid's σ along u and v (px).
    pub sigma_uv: f64,
    /// Mean intensity (gray levels).
    pub intensity: f64,
}

/// The ellipsoid of an image blob: centre `Z = b·f/d` on its centroid; semi-axes from its
/// 2σ image ellipse at that range and the disparity spread (at least `min_depth_axis`);
/// centre covariance from σ_u, σ_v (at least `sigma_seg_rel` of the ellipse's extents)
/// and σ_d² = var/n + `sigma_quant`², propagated through (u, v, d) ↦ (X, Y, Z). `None` when
/// degenerate.
pub(crate) fn blob_ellipsoid(
    b: &ImageBlob,
    geo: &StereoGeometry,
    pose: &CameraPose,
    params: &ObstacleParams,
) -> Option<Ellipsoid> {
    let d = b.disparity;
    if !(d.is_finite() && d > 0.0) {
        return None;
    }
    let bf = geo.bf();
    let Z = bf / d;
    let X = (b.centre.0 - geo.cx) * Z / geo.f;
    let Y = (b.centre.1 - geo.cy) * Z / geo.f;
    // Image ellipse (semi-axes 2σ, at least half a pixel).
    let (s1, s2, ang) = crate::geometry::cov_axes(b.cov_uv);
    let (a_px, b_px) = ((2.0 * s1).max(0.5), (2.0 * s2).max(0.5));
    // Width/height semi-axes along camera x/y: project the ellipse onto the axes.
    let (sn, cs) = ang.sin_cos();
    let half_u = ((a_px * cs).powi(2) + (b_px * sn).powi(2)).sqrt();
    let half_v = ((a_px * sn).powi(2) + (b_px * cs).powi(2)).sqrt();
    let sd = b.d_var.sqrt();
    let z_near = bf / (d + sd);
    let z_far = if d - sd > 0.05 {
        bf / (d - sd)
    } else {
        Z * 2.0
    };
    let depth = (0.5 * (z_far - z_near)).max(params.min_depth_axis);
    let axes = [half_u * Z / geo.f, half_v * Z / geo.f, depth];
    // Covariance of the centre.
    let var_d = b.d_var / b.n.max(1.0) + params.sigma_quant.powi(2);
    let J = Matrix3::new(
        Z / geo.f,
        0.0,
        -X / d,
        0.0,
        Z / geo.f,
        -Y / d,
        0.0,
        0.0,
        -Z / d,
    );
    // Segmentation uncertainty: which part of an object a region covers changes from
    // frame to frame (a pole cut at another height), so the centroid is uncertain by a
    // fraction of the region's extent along each image axis.
    let sig_u = b.sigma_uv.max(params.sigma_seg_rel * half_u);
    let sig_v = b.sigma_uv.max(params.sigma_seg_rel * half_v);
    let S = Matrix3::from_diagonal(&Vector3::new(sig_u * sig_u, sig_v * sig_v, var_d));
    let C_cam = J * S * J.transpose();
    let R = pose.R_wc();
    let C = R * C_cam * R.transpose();
    let C = (C + C.transpose()) * 0.5;
    let pw = pose.cam_to_world(&Vector3::new(X, Y, Z));
    if !(pw.iter().all(|v| v.is_finite()) && C.iter().all(|v| v.is_finite())) {
        return None;
    }
    let mut cov = [[0.0; 3]; 3];
    for (i, row) in cov.iter_mut().enumerate() {
        for (j, c) in row.iter_mut().enumerate() {
            *c = C[(i, j)];
        }
    }
    Some(Ellipsoid {
        label: b.label,
        centre: [pw.x, pw.y, pw.z],
        cov,
        axes,
        range: (pw - pose.centre()).norm(),
        disparity: d,
        intensity: b.intensity,
        image: [b.centre.0, b.centre.1, a_px, b_px, ang],
    })
}

/// Result of the obstacle stage on one frame.
#[derive(Clone, Debug, Default)]
pub struct Detections {
    /// Boundary statistics of every region (with its verdict).
    pub regions: Vec<BoundaryStats>,
    /// Reconstructed regions inside the tracking volume: the tracker's measurements.
    pub measurements: Vec<Ellipsoid>,
    /// The labelling after the split of edge-inconsistent regions into their
    /// disparity-consistent parts (`None`: nothing was split; the input labels hold).
    pub labels: Option<Vec<u32>>,
}

/// Splits every region that failed as [`Verdict::EdgeInconsistent`] or
/// [`Verdict::TooLarge`] into the connected parts of consistent disparity (issue 11): the
/// k-partition cuts by intensity *and* disparity, and a small obstacle (a pole, a sign
/// off the flight line) often ends up in one region with the tree line or the ground
/// behind it, whose boundary then mixes two ranges. Neighbouring sectors of the region
/// with valid disparities within `max(split_tol, 0.1·d)` px are joined; sectors without
/// a disparity join the part they touch first (breadth first, so a textureless panel
/// goes with its own edges); parts of fewer than `split_min_sectors` sectors stay
/// with the largest part. Returns the new labelling, or `None` when nothing split.
fn split_by_disparity(
    frame: &SegmentedFrame<'_>,
    regions: &[BoundaryStats],
    params: &ObstacleParams,
    bf: f64,
) -> Option<Vec<u32>> {
    let grid = frame.grid;
    let n = grid.len();
    let split: Vec<u32> = regions
        .iter()
        .filter(|r| {
            matches!(r.verdict, Verdict::EdgeInconsistent | Verdict::TooLarge)
                || (params.split_far
                    && matches!(
                        r.verdict,
                        Verdict::Measurement | Verdict::TooFar | Verdict::OutsideTracking
                    )
                    && (params.split_far_range <= 0.0 || bf >= params.split_far_range * r.d_median))
        })
        .map(|r| r.label)
        .collect();
    if split.is_empty() {
        return None;
    }
    let mut next = frame.labels.iter().copied().max().unwrap_or(0) + 1;
    let mut labels = frame.labels.to_vec();
    let valid = |p: usize| {
        let d = frame.disparity[p];
        d.is_finite() && d >= 0.0
    };
    let mut comp = vec![u32::MAX; n];
    let mut nb = Vec::with_capacity(4);
    let mut queue = std::collections::VecDeque::new();
    let mut any = false;
    for &l in &split {
        let members: Vec<usize> = (0..n).filter(|&p| frame.labels[p] == l).collect();
        // Connected parts of the valid sectors.
        let mut sizes: Vec<usize> = Vec::new();
        for &p in &members {
            if comp[p] != u32::MAX || !valid(p) {
                continue;
            }
            let c = sizes.len() as u32;
            sizes.push(0);
            comp[p] = c;
            queue.push_back(p);
            while let Some(a) = queue.pop_front() {
                sizes[c as usize] += 1;
                grid.neighbours(a, &mut nb);
                let da = frame.disparity[a] as f64;
                for &b in &nb {
                    if frame.labels[b] != l || comp[b] != u32::MAX || !valid(b) {
                        continue;
                    }
                    let db = frame.disparity[b] as f64;
                    if (da - db).abs() <= params.split_tol.max(0.1 * da.min(db)) {
                        comp[b] = c;
                        queue.push_back(b);
                    }
                }
            }
        }
        if sizes.len() < 2 {
            for &p in &members {
                comp[p] = u32::MAX;
            }
            continue;
        }
        // Sectors without a disparity join the part they reach first.
        for &p in &members {
            if comp[p] != u32::MAX {
                queue.push_back(p);
            }
        }
        while let Some(a) = queue.pop_front() {
            grid.neighbours(a, &mut nb);
            for &b in &nb {
                if frame.labels[b] == l && comp[b] == u32::MAX {
                    comp[b] = comp[a];
                    queue.push_back(b);
                }
            }
        }
        let mut full = vec![0usize; sizes.len()];
        let mut area = vec![0.0f64; sizes.len()];
        for &p in &members {
            if comp[p] != u32::MAX {
                full[comp[p] as usize] += 1;
                area[comp[p] as usize] += grid.areas[p] as f64;
            }
        }
        let largest = (0..full.len()).max_by_key(|&c| full[c]).unwrap_or(0);
        let mut new_label = vec![l; full.len()];
        for c in 0..full.len() {
            if c != largest
                && full[c] >= params.split_min_sectors
                && area[c] >= params.split_min_area_px
            {
                new_label[c] = next;
                next += 1;
                any = true;
            }
        }
        for &p in &members {
            if comp[p] != u32::MAX {
                labels[p] = new_label[comp[p] as usize];
            }
            comp[p] = u32::MAX;
        }
    }
    any.then_some(labels)
}

/// Whether region `x` itself carries the disparity `d_y` of its neighbour `y` (issue 11,
/// item 4). Block matching gives the sectors of `x` along an edge with a nearer surface
/// that surface's disparity (foreground fattening), so the sectors of `x` within
/// `boundary_band` hops of `ys` — `y` and every other region of `y`'s disparity — are no
/// evidence. When at least `MERGE_EVIDENCE` of the others have a valid disparity, their
/// median must agree with `d_y` (within `max(2·merge_tol, 0.3·d_y)`): a tree line or
/// the ground far behind a sign has a much smaller one. When `x` extends beyond the band
/// (`4·MERGE_EVIDENCE` sectors or more) with fewer valid ones than that (sky, a
/// textureless background), its disparity is undefined and it is not merged either.
/// A sliver lying along the edge carries no evidence against the merge.
fn supports(
    frame: &SegmentedFrame<'_>,
    x: u32,
    ys: &[u32],
    d_y: f64,
    params: &ObstacleParams,
) -> bool {
    const MERGE_EVIDENCE: usize = 3;
    let grid = frame.grid;
    let depth = band_depth(grid, frame.labels, params.boundary_band, |p, q| {
        frame.labels[p] == x && ys.contains(&frame.labels[q])
    });
    let mut away = 0usize;
    let mut d: Vec<f64> = Vec::new();
    for (p, &dp) in depth.iter().enumerate() {
        if frame.labels[p] != x || dp != u32::MAX || grid.areas[p] <= 0.0 {
            continue;
        }
        away += 1;
        let v = frame.disparity[p] as f64;
        if v.is_finite() && v >= 0.0 {
            d.push(v);
        }
    }
    if d.len() >= MERGE_EVIDENCE {
        d.sort_by(|a, b| a.total_cmp(b));
        let m = median_sorted(&d);
        return (m - d_y).abs() <= (2.0 * params.merge_tol).max(0.3 * d_y);
    }
    // Few valid sectors away from the edge: a sliver along it, or (when it extends
    // that far) a region without a disparity of its own.
    away < 4 * MERGE_EVIDENCE
}

/// Merges adjacent regions that both passed the boundary tests with compatible boundary
/// disparities (`|d̃_a − d̃_b| ≤ max(merge_tol, 0.15·d̃)`): the partition can split one
/// surface into pieces of different intensity, and block matching gives a textureless
/// neighbour (sky) the disparity of the object it touches. Returns the statistics of the
/// merged labelling, or `None` when nothing merges. A merged region that fails the
/// boundary tests is split back into its parts.
fn merge_adjacent(
    frame: &SegmentedFrame<'_>,
    regions: &[BoundaryStats],
    params: &ObstacleParams,
) -> Result<Option<Vec<BoundaryStats>>, ObstacleError> {
    let candidates = merge_candidates(frame, regions, params);
    let (accepted, background) = judge_candidates(frame, regions, &candidates, params);
    let k = regions.len();
    let mut parent: Vec<usize> = (0..k).collect();
    let mut any = false;
    for &(a, b) in &accepted {
        if background.contains(&a) || background.contains(&b) {
            continue;
        }
        let (ra, rb) = (uf_find(&mut parent, a), uf_find(&mut parent, b));
        if ra != rb {
            parent[rb] = ra;
            any = true;
        }
    }
    if !any {
        if background.is_empty() {
            return Ok(None);
        }
        let mut out = regions.to_vec();
        for &i in &background {
            out[i].verdict = Verdict::Background;
        }
        return Ok(Some(out));
    }
    let root_of: Vec<u32> = (0..k)
        .map(|i| regions[uf_find(&mut parent, i)].label)
        .collect();
    apply_merge(frame, regions, &root_of, &background, params).map(Some)
}

/// Union-find root with path halving.
fn uf_find(p: &mut [usize], mut i: usize) -> usize {
    while p[i] != i {
        p[i] = p[p[i]];
        i = p[i];
    }
    i
}

/// Index of the region labelled `l` in `regions` (sorted by label).
fn region_index(regions: &[BoundaryStats], l: u32) -> Option<usize> {
    regions.binary_search_by_key(&l, |r| r.label).ok()
}

/// Pairs `(a, b)`, `a < b`, of touching regions (indices into `regions`) that may merge:
/// `a` passed, `b` passed or is thinner than the block, their boundary disparities within
/// `max(merge_tol, 0.15·d)`.
fn merge_candidates(
    frame: &SegmentedFrame<'_>,
    regions: &[BoundaryStats],
    params: &ObstacleParams,
) -> std::collections::BTreeSet<(usize, usize)> {
    let ok = |r: &BoundaryStats| r.verdict == Verdict::Measurement && r.d_median.is_finite();
    let mut nb = Vec::with_capacity(4);
    let grid = frame.grid;
    let mut candidates = std::collections::BTreeSet::new();
    for pidx in 0..grid.len() {
        let lp = frame.labels[pidx];
        let Some(a) = region_index(regions, lp) else {
            continue;
        };
        if !ok(&regions[a]) {
            continue;
        }
        grid.neighbours(pidx, &mut nb);
        for &q in &nb {
            let lq = frame.labels[q];
            if lq == lp {
                continue;
            }
            let Some(b) = region_index(regions, lq) else {
                continue;
            };
            // A region thinner than the block (the lower part of a pole split off the
            // ground, one side of a sign) may join a passing neighbour; the merged
            // region is tested again below.
            let thin = regions[b].verdict == Verdict::TooThin && regions[b].d_median.is_finite();
            if !(ok(&regions[b]) || thin) {
                continue;
            }
            let (da, db) = (regions[a].d_median, regions[b].d_median);
            if (da - db).abs() <= params.merge_tol.max(0.15 * da.min(db)) {
                candidates.insert((a.min(b), a.max(b)));
            }
        }
    }
    candidates
}

/// Splits the candidate pairs into the accepted merges (each region carries the other's
/// disparity, [`supports`]) and the set of passing regions that are background: the one
/// of a rejected pair that does not carry the shared disparity (the larger when neither
/// does).
fn judge_candidates(
    frame: &SegmentedFrame<'_>,
    regions: &[BoundaryStats],
    candidates: &std::collections::BTreeSet<(usize, usize)>,
    params: &ObstacleParams,
) -> (Vec<(usize, usize)>, std::collections::BTreeSet<usize>) {
    // Regions of a disparity compatible with `d` (other than `not`): the surfaces that
    // may have fattened into a neighbour.
    let like = |d: f64, not: usize| -> Vec<u32> {
        regions
            .iter()
            .enumerate()
            .filter(|(i, r)| {
                *i != not
                    && r.d_median.is_finite()
                    && (r.d_median - d).abs() <= params.merge_tol.max(0.15 * d.min(r.d_median))
            })
            .map(|(_, r)| r.label)
            .collect()
    };
    let mut accepted = Vec::new();
    let mut background = std::collections::BTreeSet::new();
    for &(a, b) in candidates {
        let (la, lb) = (regions[a].label, regions[b].label);
        let (da, db) = (regions[a].d_median, regions[b].d_median);
        let sa = supports(frame, la, &like(db, a), db, params);
        let sb = supports(frame, lb, &like(da, b), da, params);
        if sa && sb {
            accepted.push((a, b));
            continue;
        }
        // Not one surface: the region that does not carry the shared disparity is the
        // background it was copied into (the larger one when neither does).
        let bg = match (sa, sb) {
            (true, false) => b,
            (false, true) => a,
            _ if regions[a].sectors >= regions[b].sectors => a,
            _ => b,
        };
        if regions[bg].verdict == Verdict::Measurement {
            background.insert(bg);
        }
    }
    (accepted, background)
}

/// Relabels every region with the label of its merge root (`root_of`, per region index)
/// and tests the merged regions again; a merge that fails the boundary tests is undone
/// (its parts keep their own verdicts); regions in `background` are marked so.
fn apply_merge(
    frame: &SegmentedFrame<'_>,
    regions: &[BoundaryStats],
    root_of: &[u32],
    background: &std::collections::BTreeSet<usize>,
    params: &ObstacleParams,
) -> Result<Vec<BoundaryStats>, ObstacleError> {
    let k = regions.len();
    let labels: Vec<u32> = frame
        .labels
        .iter()
        .map(|&l| match region_index(regions, l) {
            Some(i) => root_of[i],
            None => l,
        })
        .collect();
    let merged = SegmentedFrame {
        labels: &labels,
        ..*frame
    };
    let merged_stats = region_stats_with(&merged, params, frame.labels)?;
    let mut out = Vec::with_capacity(k);
    for mut m in merged_stats {
        let parts: Vec<usize> = (0..k).filter(|&i| root_of[i] == m.label).collect();
        if parts.len() <= 1 || m.verdict == Verdict::Measurement {
            if parts.len() == 1 && background.contains(&parts[0]) {
                m.verdict = Verdict::Background;
            }
            out.push(m);
        } else {
            out.extend(parts.into_iter().map(|i| {
                let mut r = regions[i].clone();
                if background.contains(&i) {
                    r.verdict = Verdict::Background;
                }
                r
            }));
        }
    }
    out.sort_by_key(|r| r.label);
    Ok(out)
}

/// Runs boundary statistics, the edge-consistency check, the merge of adjacent
/// compatible regions, reconstruction and the tracking-volume test on one segmented
/// frame.
pub fn detect(
    frame: &SegmentedFrame<'_>,
    geo: &StereoGeometry,
    pose: &CameraPose,
    params: &ObstacleParams,
) -> Result<Detections, ObstacleError> {
    detect_with_ground(frame, geo, pose, params, None)
}

/// As [`detect`]; the region labelled `ground` (the ground stage's label) is never an
/// obstacle nor a merge partner (verdict [`Verdict::Ground`]).
pub fn detect_with_ground(
    frame: &SegmentedFrame<'_>,
    geo: &StereoGeometry,
    pose: &CameraPose,
    params: &ObstacleParams,
    ground: Option<u32>,
) -> Result<Detections, ObstacleError> {
    params.validate()?;
    geo.validate()?;
    pose.validate()?;
    let mut regions = region_stats(frame, params)?;
    if let Some(g) = ground {
        for r in regions.iter_mut().filter(|r| r.label == g) {
            r.verdict = Verdict::Ground;
        }
    }
    // Regions that fail the edge-consistency test because the partition joined surfaces
    // at different ranges are split into their disparity-consistent parts and tested again.
    let split_labels = if params.split_min_sectors > 0 {
        split_by_disparity(frame, &regions, params, geo.bf())
    } else {
        None
    };
    let split_frame;
    let frame = match &split_labels {
        Some(l) => {
            split_frame = SegmentedFrame {
                labels: l,
                ..*frame
            };
            regions = region_stats(&split_frame, params)?;
            if let Some(g) = ground {
                for r in regions.iter_mut().filter(|r| r.label == g) {
                    r.verdict = Verdict::Ground;
                }
            }
            &split_frame
        }
        None => frame,
    };
    if params.merge_tol > 0.0 {
        if let Some(merged) = merge_adjacent(frame, &regions, params)? {
            regions = merged;
            if let Some(g) = ground {
                for r in regions.iter_mut().filter(|r| r.label == g) {
                    r.verdict = Verdict::Ground;
                }
            }
        }
    }
    let mut measurements = Vec::new();
    for st in regions.iter_mut() {
        if st.verdict != Verdict::Measurement {
            continue;
        }
        match reconstruct(st, geo, pose, params) {
            Some(e) => {
                let (s, l, h) = pose.flight_frame(&Vector3::from(e.centre));
                if std::f64::consts::PI * e.axes[0] * e.axes[1] < params.min_area_m2 {
                    st.verdict = Verdict::TooSmall;
                } else if params.tracking.contains(s, l, h) {
                    measurements.push(e);
                } else {
                    st.verdict = Verdict::OutsideTracking;
                }
            }
            None => st.verdict = Verdict::FewBoundary,
        }
    }
    Ok(Detections {
        regions,
        measurements,
        labels: split_labels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid whose sectors sit on a regular `wedges × rings` pixel lattice (cell 4 px),
    /// centred on the principal point: enough to test the statistics.
    fn lattice(rings: usize, wedges: usize) -> SectorGrid {
        let mut centres = Vec::new();
        for r in 0..rings {
            for w in 0..wedges {
                centres.push([
                    100.0 + 4.0 * w as f32 - 2.0 * wedges as f32,
                    100.0 + 4.0 * r as f32 - 2.0 * rings as f32,
                ]);
            }
        }
        SectorGrid {
            rings,
            wedges,
            centres,
            areas: vec![16.0; rings * wedges],
        }
    }

    /// Band 1: only the sectors touching another region.
    fn p1() -> ObstacleParams {
        ObstacleParams {
            boundary_band: 1,
            ..ObstacleParams::default()
        }
    }

    fn geo() -> StereoGeometry {
        StereoGeometry {
            f: 635.0,
            cx: 100.0,
            cy: 100.0,
            baseline: 0.2,
        }
    }

    fn pose() -> CameraPose {
        CameraPose {
            position: [0.0, -30.0, 6.0],
            heading_deg: 0.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
        }
    }

    #[test]
    fn pose_axes_and_round_trip() {
        let p = CameraPose {
            position: [1.0, 2.0, 3.0],
            heading_deg: 90.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
        };
        let (r, d, f) = p.axes();
        assert!((f[0] - 1.0).abs() < 1e-12 && f[1].abs() < 1e-12);
        assert!((r[1] + 1.0).abs() < 1e-12);
        assert!((d[2] + 1.0).abs() < 1e-12);
        let q = CameraPose {
            heading_deg: 33.0,
            pitch_deg: 7.0,
            roll_deg: -4.0,
            ..p
        };
        let w = Vector3::new(5.0, -3.0, 8.0);
        let back = q.cam_to_world(&q.world_to_cam(&w));
        assert!((back - w).norm() < 1e-12);
        let (s, l, h) = p.flight_frame(&Vector3::new(11.0, 2.0, 3.0));
        assert!((s - 10.0).abs() < 1e-12 && l.abs() < 1e-12 && h.abs() < 1e-12);
    }

    /// A 6×8 block region with disparity `d` on its boundary and noise inside, on a
    /// background without disparity.
    fn frame_with_block(d: f32, boundary_noise: f32) -> (SectorGrid, Vec<u32>, Vec<f32>, Vec<f32>) {
        let (rings, wedges) = (20, 24);
        let g = lattice(rings, wedges);
        let mut labels = vec![0u32; rings * wedges];
        let mut disp = vec![f32::NAN; rings * wedges];
        let mut inten = vec![80.0f32; rings * wedges];
        for r in 7..13 {
            for w in 8..16 {
                let p = r * wedges + w;
                labels[p] = 1;
                inten[p] = 220.0;
                let edge = r == 7 || r == 12 || w == 8 || w == 15;
                disp[p] = if edge {
                    d + boundary_noise * if (r + w) % 2 == 0 { 1.0 } else { -1.0 }
                } else {
                    // Interior of a low-contrast region: garbage that must be ignored.
                    25.0 * ((r * 7 + w * 3) % 5) as f32
                };
            }
        }
        (g, labels, inten, disp)
    }

    #[test]
    fn boundary_statistics_ignore_interior() {
        let (g, labels, inten, disp) = frame_with_block(8.0, 0.2);
        let f = SegmentedFrame {
            grid: &g,
            labels: &labels,
            intensity: &inten,
            disparity: &disp,
        };
        let st = region_stats(&f, &p1()).unwrap();
        assert_eq!(st.len(), 2);
        let r = &st[1];
        assert_eq!(r.sectors, 48);
        assert_eq!(r.boundary, 24);
        assert_eq!(r.boundary_valid, 24);
        assert!((r.d_median - 8.0).abs() < 0.21);
        assert!((r.d_var - 0.04).abs() < 1e-6, "{}", r.d_var);
        assert_eq!(r.verdict, Verdict::Measurement);
        assert!((r.intensity - 220.0).abs() < 1e-9);
        // Background: no valid disparity anywhere.
        assert_eq!(st[0].verdict, Verdict::TooLarge);
    }

    #[test]
    fn band_and_robust_variance() {
        let (g, labels, inten, mut disp) = frame_with_block(8.0, 0.1);
        // The outermost ring of the block loses its disparity (left/right check), the
        // second ring has the right one, and two gross mismatches sit on the boundary.
        let wedges = 24;
        for r in 7..13 {
            for w in 8..16 {
                let p = r * wedges + w;
                let edge = r == 7 || r == 12 || w == 8 || w == 15;
                let second = !edge && (r == 8 || r == 11 || w == 9 || w == 14);
                if edge {
                    disp[p] = f32::NAN;
                } else if second {
                    disp[p] = 8.0;
                }
            }
        }
        disp[8 * wedges + 10] = 19.3;
        disp[8 * wedges + 11] = 0.2;
        let f = SegmentedFrame {
            grid: &g,
            labels: &labels,
            intensity: &inten,
            disparity: &disp,
        };
        // Band 1 sees no valid disparity; band 2 sees the second ring.
        assert_eq!(
            region_stats(&f, &p1()).unwrap()[1].verdict,
            Verdict::FewBoundary
        );
        let p2 = ObstacleParams {
            boundary_band: 2,
            ..ObstacleParams::default()
        };
        let st = &region_stats(&f, &p2).unwrap()[1];
        assert_eq!(st.boundary, 24 + 16);
        assert_eq!(st.boundary_valid, 16);
        assert_eq!(st.boundary_inliers, 14);
        assert!(st.d_var < 1e-9 && (st.d_median - 8.0).abs() < 1e-9);
        assert_eq!(st.verdict, Verdict::Measurement);
        // Widely scattered boundary disparities: the edge-consistency check fails.
        for w in 9..15 {
            disp[8 * wedges + w] = if w % 2 == 0 { 19.0 } else { 1.0 };
            disp[11 * wedges + w] = if w % 2 == 0 { 25.0 } else { 2.0 };
        }
        let f = SegmentedFrame {
            grid: &g,
            labels: &labels,
            intensity: &inten,
            disparity: &disp,
        };
        assert_eq!(
            region_stats(&f, &p2).unwrap()[1].verdict,
            Verdict::EdgeInconsistent
        );
    }

    #[test]
    fn adjacent_compatible_regions_merge() {
        // Two blocks side by side (wedges 8..16 and 16..24), different intensity.
        let two = |d2: f32| {
            let (rings, wedges) = (20, 32);
            let g = lattice(rings, wedges);
            let mut labels = vec![0u32; rings * wedges];
            let mut disp = vec![f32::NAN; rings * wedges];
            let mut inten = vec![80.0f32; rings * wedges];
            for r in 7..13 {
                for w in 8..24 {
                    let p = r * wedges + w;
                    let right = w >= 16;
                    labels[p] = if right { 2 } else { 1 };
                    inten[p] = if right { 140.0 } else { 220.0 };
                    disp[p] = if right { d2 } else { 8.0 };
                }
            }
            (g, labels, inten, disp)
        };
        let run = |d2: f32| {
            let (g, labels, inten, disp) = two(d2);
            let f = SegmentedFrame {
                grid: &g,
                labels: &labels,
                intensity: &inten,
                disparity: &disp,
            };
            detect(&f, &geo(), &pose(), &p1()).unwrap()
        };
        let same = run(8.2);
        assert_eq!(same.measurements.len(), 1, "{:?}", same.regions);
        // The merged ellipse spans both blocks: 16 wedges × 4 px wide.
        let e = &same.measurements[0];
        assert!(e.image[2] > 25.0, "{:?}", e.image);
        let apart = run(3.0);
        assert_eq!(apart.measurements.len(), 2);
        let never = ObstacleParams {
            merge_tol: 0.0,
            ..p1()
        };
        let (g, labels, inten, disp) = two(8.2);
        let f = SegmentedFrame {
            grid: &g,
            labels: &labels,
            intensity: &inten,
            disparity: &disp,
        };
        assert_eq!(
            detect(&f, &geo(), &pose(), &never)
                .unwrap()
                .measurements
                .len(),
            2
        );
        // A merge that fails a test (here: too large) is undone.
        let small = ObstacleParams {
            max_region_fraction: 0.1,
            ..p1()
        };
        let d = detect(&f, &geo(), &pose(), &small).unwrap();
        assert_eq!(d.measurements.len(), 2);
    }

    /// A sign (label 1, d = 8) inside a sky region (label 3) whose sectors along the
    /// sign carry the sign's disparity (foreground fattening) and are otherwise empty,
    /// or (`trees`) hold a far tree line (d = 0.8) along its top; a second half of the
    /// sign (label 2) beside it.
    fn sign_in_sky(trees: bool) -> (SectorGrid, Vec<u32>, Vec<f32>, Vec<f32>) {
        let (rings, wedges) = (20, 32);
        let g = lattice(rings, wedges);
        let mut labels = vec![0u32; rings * wedges];
        let mut disp = vec![f32::NAN; rings * wedges];
        let mut inten = vec![80.0f32; rings * wedges];
        for r in 3..17 {
            for w in 4..28 {
                let p = r * wedges + w;
                labels[p] = 3;
                inten[p] = 130.0;
                if trees && r < 6 {
                    disp[p] = 0.8;
                }
            }
        }
        for r in 8..12 {
            for w in 12..20 {
                let p = r * wedges + w;
                labels[p] = if w < 16 { 1 } else { 2 };
                inten[p] = if w < 16 { 220.0 } else { 200.0 };
                disp[p] = 8.0;
            }
        }
        // Fattening: sky sectors touching the sign get its disparity.
        let mut nb = Vec::new();
        let l0 = labels.clone();
        for p in 0..rings * wedges {
            if l0[p] != 3 {
                continue;
            }
            g.neighbours(p, &mut nb);
            if nb.iter().any(|&q| l0[q] == 1 || l0[q] == 2) {
                disp[p] = 8.1;
            }
        }
        (g, labels, inten, disp)
    }

    #[test]
    fn sign_is_not_merged_with_sky_or_tree_line() {
        for trees in [false, true] {
            let (g, labels, inten, disp) = sign_in_sky(trees);
            let f = SegmentedFrame {
                grid: &g,
                labels: &labels,
                intensity: &inten,
                disparity: &disp,
            };
            let p = p1();
            // The sky's disparity away from the sign is undefined (or the tree line's
            // 0.8 px): it does not carry the sign's 8 px.
            assert!(!supports(&f, 3, &[1, 2], 8.0, &p), "trees {trees}");
            // The sign's does; its halves carry each other's.
            assert!(supports(&f, 1, &[3], 8.1, &p));
            assert!(supports(&f, 1, &[2], 8.0, &p) && supports(&f, 2, &[1], 8.0, &p));
            let det = detect(&f, &geo(), &pose(), &p).unwrap();
            // One obstacle: the two halves merged, the sky not.
            let st = |l: u32| det.regions.iter().find(|r| r.label == l);
            assert!(st(2).is_none(), "halves not merged: {:?}", det.regions);
            let sign = st(1).unwrap();
            assert_eq!(sign.verdict, Verdict::Measurement);
            assert_eq!(sign.sectors, 32, "sign region grew: {sign:?}");
            // The sky took the sign's disparity only along the sign: background, no
            // second obstacle at the sign's range with the sky's centroid.
            let sky = st(3).unwrap().verdict;
            assert_ne!(sky, Verdict::Measurement, "trees {trees}");
            if !trees {
                // It passed the boundary tests on the copied disparity alone.
                assert_eq!(sky, Verdict::Background);
            }
            assert_eq!(det.measurements.len(), 1);
        }
    }

    #[test]
    fn edge_consistency_rejects_noisy_boundary() {
        let (g, labels, inten, disp) = frame_with_block(8.0, 2.0);
        let f = SegmentedFrame {
            grid: &g,
            labels: &labels,
            intensity: &inten,
            disparity: &disp,
        };
        let st = region_stats(&f, &p1()).unwrap();
        assert_eq!(st[1].verdict, Verdict::EdgeInconsistent);
        let loose = ObstacleParams {
            max_boundary_var: 5.0,
            ..p1()
        };
        assert_eq!(
            region_stats(&f, &loose).unwrap()[1].verdict,
            Verdict::Measurement
        );
    }

    #[test]
    fn a_block_sized_patch_near_the_camera_is_too_small() {
        // The 32 × 24 px block at 8 px of disparity (15.9 m: 0.8 × 0.6 m) is measured; the
        // same pixels at 30 px (4.2 m: 21 × 16 cm, a weak-texture patch's arbitrary
        // disparity) are below the 0.1 m² floor, and measured again with the floor off.
        let run = |d: f32, min_area_m2: f64| {
            let (g, labels, inten, disp) = frame_with_block(d, 0.0);
            let f = SegmentedFrame {
                grid: &g,
                labels: &labels,
                intensity: &inten,
                disparity: &disp,
            };
            let p = ObstacleParams {
                min_area_m2,
                ..p1()
            };
            detect(&f, &geo(), &pose(), &p).unwrap()
        };
        assert_eq!(ObstacleParams::default().min_area_m2, 0.1);
        let far = run(8.0, 0.1);
        assert_eq!(far.measurements.len(), 1);
        let a = far.measurements[0].axes;
        assert!(std::f64::consts::PI * a[0] * a[1] > 0.2, "{a:?}");
        let near = run(30.0, 0.1);
        assert!(near.measurements.is_empty());
        assert_eq!(near.regions[1].verdict, Verdict::TooSmall);
        let off = run(30.0, 0.0);
        assert_eq!(off.measurements.len(), 1);
        assert_eq!(off.regions[1].verdict, Verdict::Measurement);
        let a = off.measurements[0].axes;
        assert!(std::f64::consts::PI * a[0] * a[1] < 0.1, "{a:?}");
        // A parameter file without the key gets the default floor, not 0.
        let mut v = serde_json::to_value(ObstacleParams::default()).unwrap();
        v.as_object_mut().unwrap().remove("min_area_m2");
        let back: ObstacleParams = serde_json::from_value(v).unwrap();
        assert_eq!(back.min_area_m2, 0.1);
        let bad = ObstacleParams {
            min_area_m2: f64::NAN,
            ..ObstacleParams::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("min_area_m2"));
    }

    #[test]
    fn reconstruction_matches_stereo_geometry() {
        let (g, labels, inten, disp) = frame_with_block(8.0, 0.0);
        let f = SegmentedFrame {
            grid: &g,
            labels: &labels,
            intensity: &inten,
            disparity: &disp,
        };
        let det = detect(&f, &geo(), &pose(), &p1()).unwrap();
        assert_eq!(det.measurements.len(), 1);
        let e = &det.measurements[0];
        let Z = 127.0 / 8.0;
        // Block centroid: wedges 8..16 → u = 100 + 4·11.5 − 48 = 98, rings 7..13 → v = 100 + 4·9.5 − 40 = 98.
        let X = (98.0 - 100.0) * Z / 635.0;
        let Y = (98.0 - 100.0) * Z / 635.0;
        // Heading north: camera x = east, y = down, z = north.
        assert!((e.centre[0] - X).abs() < 1e-9);
        assert!((e.centre[1] - (-30.0 + Z)).abs() < 1e-9);
        assert!((e.centre[2] - (6.0 - Y)).abs() < 1e-9);
        // Range variance dominated by the disparity quantisation: σ_Z = Z²/bf · σ_q.
        let sz = e.cov[1][1].sqrt();
        let expect = Z * Z / 127.0 * 0.35;
        assert!((sz - expect).abs() / expect < 0.02, "{sz} vs {expect}");
        // Width semi-axis ≈ half the block width (8 wedges × 4 px) in metres.
        let half_w = e.axes[0] * 635.0 / Z;
        assert!(half_w > 13.0 && half_w < 20.0, "{half_w}");
        assert!(e.axes[1] < e.axes[0]);
    }

    #[test]
    fn tracking_volume_and_errors() {
        let (g, labels, inten, disp) = frame_with_block(1.0, 0.0);
        let f = SegmentedFrame {
            grid: &g,
            labels: &labels,
            intensity: &inten,
            disparity: &disp,
        };
        let det = detect(&f, &geo(), &pose(), &p1()).unwrap();
        assert!(det.measurements.is_empty());
        assert_eq!(det.regions[1].verdict, Verdict::TooFar);
        let short = &labels[..10];
        let bad = SegmentedFrame { labels: short, ..f };
        let e = detect(&bad, &geo(), &pose(), &p1()).unwrap_err();
        assert!(e.to_string().contains("labels"), "{e}");
        let mut p = pose();
        p.position[1] = f64::NAN;
        assert!(detect(&f, &geo(), &p, &p1()).is_err());
    }

    /// A 16 × 32 lattice with region 1 over rings 2..14 × wedges 4..28 at disparity
    /// `d(ring, wedge)`, the rest unlabelled without disparity, flat intensity.
    fn block_region(d: impl Fn(usize, usize) -> f32) -> (SectorGrid, Vec<u32>, Vec<f32>, Vec<f32>) {
        let (rings, wedges) = (16, 32);
        let n = rings * wedges;
        let mut labels = vec![0u32; n];
        let mut disp = vec![f32::NAN; n];
        for r in 2..14 {
            for w in 4..28 {
                labels[r * wedges + w] = 1;
                disp[r * wedges + w] = d(r, w);
            }
        }
        (lattice(rings, wedges), labels, disp, vec![100.0f32; n])
    }

    /// A region the partition drew over a near surface (8 px) and the tree line behind
    /// it (2 px), next to the sky: edge-inconsistent as one region; split by disparity,
    /// the near part is measured on its own at its own disparity.
    #[test]
    fn inconsistent_region_splits_into_its_ranges() {
        // Equal boundary shares: the median falls between the two ranges.
        let (g, labels, disp, inten) = block_region(|_, w| if w < 16 { 8.0 } else { 2.0 });
        let f = SegmentedFrame {
            grid: &g,
            labels: &labels,
            intensity: &inten,
            disparity: &disp,
        };
        let never = ObstacleParams {
            split_min_sectors: 0,
            ..p1()
        };
        let det = detect(&f, &geo(), &pose(), &never).unwrap();
        assert!(det.labels.is_none());
        assert_eq!(det.regions[1].verdict, Verdict::EdgeInconsistent);
        assert!(det
            .measurements
            .iter()
            .all(|e| (e.disparity - 8.0).abs() > 1.0));
        let det = detect(&f, &geo(), &pose(), &p1()).unwrap();
        let l = det.labels.as_ref().expect("split");
        let near: Vec<&Ellipsoid> = det
            .measurements
            .iter()
            .filter(|e| (e.disparity - 8.0).abs() < 1e-9)
            .collect();
        assert_eq!(near.len(), 1, "{:?}", det.regions);
        let part = near[0].label;
        assert_eq!(l.iter().filter(|&&x| x == part).count(), 12 * 12);
        // The far part is a region of its own and consistent now too.
        let far: Vec<&BoundaryStats> = det
            .regions
            .iter()
            .filter(|r| (r.d_median - 2.0).abs() < 1e-9)
            .collect();
        assert_eq!(far.len(), 1, "{:?}", det.regions);
        assert_eq!(far[0].verdict, Verdict::Measurement);
        assert_ne!(far[0].label, part);
        assert_eq!(far[0].sectors, 12 * 12);
        // A part smaller than the area floor stays where it was.
        let tiny = ObstacleParams {
            split_min_area_px: 12.0 * 12.0 * 16.0 + 1.0,
            ..p1()
        };
        assert!(detect(&f, &geo(), &pose(), &tiny).unwrap().labels.is_none());
    }

    /// A near panel (8 px) inside a region whose boundary is all far (2 px): the boundary
    /// tests pass on the far edge, so only `split_far` splits the panel out.
    #[test]
    fn enclosed_near_part_splits_only_with_split_far() {
        let (g, labels, disp, inten) = block_region(|r, w| {
            let inner = (6..10).contains(&r) && (12..20).contains(&w);
            if inner {
                8.0
            } else {
                2.0
            }
        });
        let f = SegmentedFrame {
            grid: &g,
            labels: &labels,
            intensity: &inten,
            disparity: &disp,
        };
        let det = detect(&f, &geo(), &pose(), &p1()).unwrap();
        assert!(det.labels.is_none(), "{:?}", det.regions);
        assert!(det
            .measurements
            .iter()
            .all(|e| (e.disparity - 8.0).abs() > 1.0));
        let far = ObstacleParams {
            split_far: true,
            ..p1()
        };
        let det = detect(&f, &geo(), &pose(), &far).unwrap();
        let l = det.labels.as_ref().expect("split");
        let near: Vec<&Ellipsoid> = det
            .measurements
            .iter()
            .filter(|e| (e.disparity - 8.0).abs() < 1e-9)
            .collect();
        assert_eq!(near.len(), 1, "{:?}", det.regions);
        assert_eq!(l.iter().filter(|&&x| x == near[0].label).count(), 4 * 8);
        // `split_far_range`: the region's median disparity is 2 px, 63.5 m (b·f = 127 m·px):
        // split from 30 m on, not when only regions beyond 70 m are.
        for (range, splits) in [(30.0, true), (63.0, true), (70.0, false)] {
            let q = ObstacleParams {
                split_far_range: range,
                ..far
            };
            let det = detect(&f, &geo(), &pose(), &q).unwrap();
            assert_eq!(det.labels.is_some(), splits, "{range} m");
        }
        let bad = ObstacleParams {
            split_far_range: -1.0,
            ..far
        };
        match detect(&f, &geo(), &pose(), &bad) {
            Err(ObstacleError::Param { field, .. }) => assert_eq!(field, "split_far_range"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn collision_test_with_extent() {
        let v = ObstacleParams::default().collision;
        // Centre 0.5 m below the volume: in with a vertical half extent of 1 m, not without.
        assert!(!v.contains(20.0, 0.0, -3.5));
        assert!(v.reaches(20.0, 0.0, -3.5, [0.0, 0.0, 1.0]));
        assert!(!v.reaches(20.0, 0.0, -4.5, [0.0, 0.0, 1.0]));
        assert!(v.reaches(20.0, -3.4, 0.0, [0.0, 0.5, 0.0]));
        assert!(!v.reaches(20.0, -3.6, 0.0, [0.0, 0.5, 0.0]));
        // The along-track range is the centre's.
        assert!(!v.reaches(61.0, 0.0, 0.0, [5.0, 0.0, 0.0]));
        // Non-finite extents count as none.
        assert!(!v.reaches(20.0, 0.0, -3.5, [0.0, 0.0, f64::NAN]));
        let p = ObstacleParams {
            collision_extent: 0.5,
            collision_extent_vertical: 0.0,
            ..ObstacleParams::default()
        };
        let e = crate::vista::tracker::collision_extent(&[1.0, 2.0, 3.0], &p);
        assert_eq!(e, [1.5, 0.5, 1.0]);
        // The default: the whole vertical semi-axis, nothing along or across.
        let e =
            crate::vista::tracker::collision_extent(&[1.0, 2.0, 3.0], &ObstacleParams::default());
        assert_eq!(e, [0.0, 0.0, 2.0]);
        // The vertical fraction alone: only the height semi-axis counts.
        let p = ObstacleParams {
            collision_extent_vertical: 0.5,
            ..ObstacleParams::default()
        };
        let e = crate::vista::tracker::collision_extent(&[1.0, 2.0, 3.0], &p);
        assert_eq!(e, [0.0, 0.0, 1.0]);
        let p = ObstacleParams {
            collision_extent: 0.25,
            collision_extent_vertical: 0.5,
            ..ObstacleParams::default()
        };
        let e = crate::vista::tracker::collision_extent(&[1.0, 2.0, 3.0], &p);
        assert_eq!(e, [0.75, 0.25, 1.0]);
        assert!(ObstacleParams {
            collision_extent_vertical: 1.5,
            ..ObstacleParams::default()
        }
        .validate()
        .is_err());
    }

    #[test]
    fn volumes() {
        let v = ObstacleParams::default().collision;
        assert!(v.contains(20.0, 2.9, -2.9));
        assert!(!v.contains(20.0, 3.1, 0.0));
        assert!(!v.contains(61.0, 0.0, 0.0));
        assert!(!v.contains(1.0, 0.0, 0.0));
        let t = ObstacleParams::default().tracking;
        assert!(t.contains(50.0, 30.0, 0.0));
        assert!(!t.contains(50.0, 40.0, 0.0));
    }
}
