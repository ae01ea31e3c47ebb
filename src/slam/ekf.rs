//! Augmented-state EKF (the stochastic map).
//!
//! # State layout
//! `x = [x_v (6) | p_1 (2) | p_2 (2) | …]`, `x_v = [x, y, ψ, ẋ, ẏ, ψ̇]` (world frame),
//! `p_i = [x_i, y_i]` (world frame). The full target state of SPEC eq. 20 is
//! `x_i = [x_i, y_i, s_i, φ1_i]`; the two features `(s_i, φ1_i)` are held beside the joint
//! state, each target with its own 2×2 covariance.
//!
//! **Why the features live outside the joint covariance.** The features are observed
//! directly (`h = s_i`, `h = φ1_i`), do not depend on the vehicle, and are initialised from
//! the observation alone (`G_v` has zero feature rows). With an `R` that has no
//! position–feature cross terms (the front end produces none; cross terms given in an
//! [`Observation`]'s `R` are dropped), their cross-covariance with the
//! vehicle and the other targets is zero at augmentation and stays zero under every
//! prediction and update. Keeping them in `P` would only add exact zeros: the decoupled
//! form is the same filter, with `P` of size `6 + 2N` instead of `6 + 4N` (4× less memory,
//! ~4–8× less time per update on a 200-target map).
//!
//! # Update
//! All associated observations of a frame are applied as one stacked update
//! (`ν = z − h(x̂)`, `S = H P Hᵀ + R`, `W = P Hᵀ S⁻¹`). The covariance uses the Joseph form
//! `P⁺ = (I − W H) P (I − W H)ᵀ + W R Wᵀ`, evaluated in `O(n² m)` through the identity
//! `P⁺ = P + E Wᵀ + W Eᵀ`, `E = ½ W S − P Hᵀ`, which is symmetric by construction (only the
//! lower triangle is computed, then mirrored). `S` is checked by Cholesky; `P`'s diagonal
//! after every update, and the full `P` by Cholesky while `dim ≤ full_pd_check_max_dim`
//! (or on demand via [`StochasticMap::check_positive_definite`]).
#![allow(non_snake_case)]

use super::{Observation, SlamError};
use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Matrix4, Matrix6, Vector2, Vector4, Vector6};

/// Vehicle state dimension `[x, y, ψ, ẋ, ẏ, ψ̇]`.
pub const VEHICLE_DIM: usize = 6;
/// Per-target dimension inside the joint state (world x, y).
pub const TARGET_JOINT_DIM: usize = 2;
/// Full per-target state dimension `[x, y, s, φ1]`.
pub const TARGET_DIM: usize = 4;

/// Stable target identifier (never reused within one map).
pub type TargetId = u64;

pub use crate::geometry::wrap_angle;

/// Default measurement noise, used when an observation carries no `R`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeasurementNoise {
    /// Range standard deviation (m).
    pub sigma_range: f64,
    /// Bearing standard deviation (rad).
    pub sigma_bearing: f64,
    /// Floor added to both Cartesian axes (m), keeps `R` PD at zero range.
    pub sigma_floor: f64,
    /// Size standard deviation (m²).
    pub sigma_size: f64,
    /// First-moment standard deviation.
    pub sigma_phi1: f64,
}

impl Default for MeasurementNoise {
    fn default() -> Self {
        MeasurementNoise {
            sigma_range: 0.05,
            sigma_bearing: 0.5f64.to_radians(),
            sigma_floor: 0.01,
            sigma_size: 0.05,
            sigma_phi1: 0.02,
        }
    }
}

impl MeasurementNoise {
    /// The 4×4 covariance over `(x, y, size, phi1)` of a return at `(x, y)`: polar noise
    /// `diag(σ_r², σ_θ²)` mapped to Cartesian, plus the floor; features independent.
    pub fn R(&self, x: f64, y: f64) -> Matrix4<f64> {
        let r = x.hypot(y);
        let th = y.atan2(x);
        let (s, c) = th.sin_cos();
        // J = ∂(x,y)/∂(r,θ)
        let J = Matrix2::new(c, -r * s, s, r * c);
        let D = Matrix2::new(
            self.sigma_range.powi(2),
            0.0,
            0.0,
            self.sigma_bearing.powi(2),
        );
        let Rxy = J * D * J.transpose() + Matrix2::identity() * self.sigma_floor.powi(2);
        let mut R = Matrix4::zeros();
        R.fixed_view_mut::<2, 2>(0, 0).copy_from(&Rxy);
        R[(2, 2)] = self.sigma_size.powi(2);
        R[(3, 3)] = self.sigma_phi1.powi(2);
        R
    }
}

/// Parameters of the stochastic map.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MapParams {
    /// Acceleration noise `σ_ẍ, σ_ÿ` (m/s²) and `σ_ψ̈` (rad/s²) of the constant-velocity
    /// model: `Q = G diag(σ²) Gᵀ`.
    pub sigma_acc: [f64; 3],
    /// Default measurement noise.
    pub noise: MeasurementNoise,
    /// Variances given to a new target's size / φ1 when its first observation lacks them.
    pub feature_prior_var: [f64; 2],
    /// Full Cholesky check of `P` after each update while `dim ≤` this (0 = never).
    pub full_pd_check_max_dim: usize,
    /// First-estimates Jacobian (Huang, Mourikis & Roumeliotis 2008): the heading column of
    /// the observation Jacobian, `∂h/∂ψ`, is evaluated at each target's *first* position
    /// estimate instead of its current one. The standard EKF re-linearises at estimates that
    /// each update moves, which gives the filter heading information that the data do not
    /// hold (the global rotation is unobservable), and the map becomes over-confident; with
    /// first estimates the linearised system keeps the unobservable rotation.
    /// Off by default: on the tank Monte-Carlo (exact noise, 50 runs) it changes the map
    /// NEES by < 0.01; the over-confidence there came from the initial-time offset.
    #[serde(default)]
    pub first_estimates_jacobian: bool,
    /// Local-submap (compressed) EKF for large maps (`None`: the dense EKF). See
    /// [`LocalSubmap`].
    #[serde(default)]
    pub local_submap: Option<LocalSubmap>,
    /// Odometry bias estimation (`None`: off, the odometry is taken as unbiased). See
    /// [`OdometryBias`].
    #[serde(default)]
    pub odometry_bias: Option<OdometryBias>,
}

/// Odometry bias states (issue 10, item 9): wheel odometry has a scale error and a gyro a
/// bias that its stated covariance leaves out, so a filter that takes it as white noise
/// drifts by more than its covariance says, and becomes over-confident (gates too small at
/// a revisit, NIS and pose-step flags). With bias estimation, vehicle states 3 and 5 (the
/// velocity slots of the constant-velocity model, which an odometry prediction does not use)
/// hold the **wheel-scale error** `s` (the true displacement is `(1 + s)` times the measured)
/// and the **gyro bias** `b` (rad/s, the true turn is the measured minus `b · Δt`); state 4
/// is unused (0). [`StochasticMap::predict_odometry_over`] propagates them with their
/// Jacobians, and landmark updates estimate them through the cross-covariances.
/// A map with bias estimation starts with `s = b = 0` and the prior variances below
/// (whatever `x_v0` and `P_v0` say for states 3–5), and [`StochasticMap::predict`] (the
/// constant-velocity model, used when a frame has no odometry) only adds the random walks.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OdometryBias {
    /// Prior 1σ of the scale error (unitless, e.g. 0.03 for 3 %).
    pub scale_sigma: f64,
    /// Prior 1σ of the gyro bias (rad/s).
    pub gyro_sigma: f64,
    /// Random walk of the scale error (1σ per √s).
    pub scale_walk: f64,
    /// Random walk of the gyro bias (rad/s per √s).
    pub gyro_walk: f64,
}

impl OdometryBias {
    /// The defaults of `[tracker] odometry_bias = true`: 3 % scale and 0.005 rad/s
    /// (≈ 0.29 °/s) gyro-bias priors, random walks of 1e-4 per √s on both (≈ 0.3 % and
    /// 0.15 °/s over 10 minutes). Without a walk the states take the bias as constant and
    /// become certain of a stale value when it changes (a gyro bias stepping from 0.2 to
    /// −0.15 °/s was estimated as −0.01 ± 0.005 °/s, 30σ off; see the
    /// `a_changing_gyro_bias_needs_the_random_walk` test); on the 30 CLI landmark worlds,
    /// whose biases are constant, the walks cost nothing (health ok 15 → 16, final error
    /// median 0.50 → 0.48 m).
    pub const DEFAULT: OdometryBias = OdometryBias {
        scale_sigma: 0.03,
        gyro_sigma: 0.005,
        scale_walk: 1e-4,
        gyro_walk: 1e-4,
    };

    /// Checks every field (finite, ≥ 0; the priors > 0); the error names it.
    pub fn validate(&self) -> Result<(), SlamError> {
        for (name, v, strict) in [
            ("odometry_bias.scale_sigma", self.scale_sigma, true),
            ("odometry_bias.gyro_sigma", self.gyro_sigma, true),
            ("odometry_bias.scale_walk", self.scale_walk, false),
            ("odometry_bias.gyro_walk", self.gyro_walk, false),
        ] {
            if !(v.is_finite() && (v > 0.0 || (!strict && v == 0.0))) {
                return Err(SlamError::InvalidParameter {
                    name: name.into(),
                    value: v,
                });
            }
        }
        Ok(())
    }
}

/// State index of the wheel-scale error with [`OdometryBias`].
pub const SCALE_STATE: usize = 3;
/// State index of the gyro bias with [`OdometryBias`].
pub const GYRO_STATE: usize = 5;

/// `m ← (I + E) m` on the vehicle rows (`E` given as `(row, col, value)`, vehicle indices).
fn vehicle_rows_apply(m: &mut DMatrix<f64>, e: &[(usize, usize, f64)]) {
    for j in 0..m.ncols() {
        let mut v = [0.0; VEHICLE_DIM];
        for (a, va) in v.iter_mut().enumerate() {
            *va = m[(a, j)];
        }
        for &(a, b, w) in e {
            m[(a, j)] += w * v[b];
        }
    }
}

/// `m ← m (I + E)ᵀ` on the vehicle columns.
fn vehicle_cols_apply(m: &mut DMatrix<f64>, e: &[(usize, usize, f64)]) {
    for i in 0..m.nrows() {
        let mut v = [0.0; VEHICLE_DIM];
        for (a, va) in v.iter_mut().enumerate() {
            *va = m[(i, a)];
        }
        for &(a, b, w) in e {
            m[(i, a)] += w * v[b];
        }
    }
}

/// Settings of the local-submap (compressed) EKF (Guivant & Nebot 2001): updates touch only
/// an *active* set `A` (the vehicle and the targets near it), `O(|A|²)` each; the effect on
/// the rest `B` is accumulated exactly in `φ` (`|A| × |A₀|`) and `ψ` (`|A₀| × |A₀|`) and
/// folded into the full covariance when the active set changes (`O(|B|² |A₀|)`):
/// `P_AB = φ P⁰_{A₀B}`, `P_BB = P⁰_BB − P⁰_{BA₀} ψ P⁰_{A₀B}`, and `x_B += P⁰_{BA₀} φᵀ Hᵀ S⁻¹ ν`
/// at every update. The same filter as the dense EKF up to rounding.
///
/// A target is *possibly reachable* when `d − 7 σ < reach`, `d` the distance of its mean to
/// the vehicle's, `σ² = σ²_pose + d² σ²_ψ + tr P_tt` (its covariance at the last fold, an
/// upper bound since covariances only shrink between folds). The active set is refolded as
/// soon as a target outside it is possibly reachable, and then holds every target possibly
/// reachable within `reach + margin`. Associators may skip targets outside the active set
/// ([`StochasticMap::is_active`]): with `reach` ≥ the sensor range (plus the observation
/// noise), such a target is out of view and outside every gate.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LocalSubmap {
    /// Distance (m) within which targets must be active.
    pub reach: f64,
    /// Extra distance (m) of the active set chosen at a fold (hysteresis).
    pub margin: f64,
}

impl Default for MapParams {
    fn default() -> Self {
        MapParams {
            sigma_acc: [0.05, 0.05, 0.02],
            noise: MeasurementNoise::default(),
            feature_prior_var: [1.0e2, 1.0e2],
            full_pd_check_max_dim: 64,
            first_estimates_jacobian: false,
            local_submap: None,
            odometry_bias: None,
        }
    }
}

/// Odometry between two frames, in the vehicle frame at the earlier frame:
/// displacement `(dx, dy)` (m) and heading change `dψ` (rad), with covariance `Q` (3×3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry {
    /// Forward displacement (m, vehicle frame at the earlier frame).
    pub dx: f64,
    /// Leftward displacement (m, same frame).
    pub dy: f64,
    /// Heading change (rad, positive to the left).
    pub dpsi: f64,
    /// Covariance of `(dx, dy, dψ)` (3×3, m² and rad²).
    pub Q: Matrix3<f64>,
}

impl Odometry {
    /// Errors with [`SlamError::NonFinite`] if any component or covariance entry is not
    /// finite.
    pub fn validate(&self) -> Result<(), SlamError> {
        if !(self.dx.is_finite() && self.dy.is_finite() && self.dpsi.is_finite()) {
            return Err(SlamError::NonFinite {
                field: "odometry.(dx,dy,dpsi)".into(),
            });
        }
        if self.Q.iter().any(|v| !v.is_finite()) {
            return Err(SlamError::NonFinite {
                field: "odometry.Q".into(),
            });
        }
        Ok(())
    }
}

/// Dead-reckoning measurements of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeadReckoning {
    /// Velocity in the vehicle frame (forward, left) in m/s (e.g. a DVL), with its 2×2
    /// covariance.
    pub velocity: Option<(Vector2<f64>, Matrix2<f64>)>,
    /// Heading ψ (rad, world frame) and its variance (e.g. a compass / integrated gyro).
    pub heading: Option<(f64, f64)>,
}

impl DeadReckoning {
    /// Errors with [`SlamError::NonFinite`] if any value present is not finite.
    pub fn validate(&self) -> Result<(), SlamError> {
        if let Some((v, R)) = &self.velocity {
            if v.iter().chain(R.iter()).any(|a| !a.is_finite()) {
                return Err(SlamError::NonFinite {
                    field: "dead_reckoning.velocity".into(),
                });
            }
        }
        if let Some((h, r)) = self.heading {
            if !(h.is_finite() && r.is_finite()) {
                return Err(SlamError::NonFinite {
                    field: "dead_reckoning.heading".into(),
                });
            }
        }
        Ok(())
    }
}

/// Feature part of a target: `(s, φ1)` and its 2×2 covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Features {
    f: Vector2<f64>,
    Pf: Matrix2<f64>,
}

/// One target's estimate, `x = [x, y, s, φ1]` with its 4×4 marginal covariance (the
/// position–feature block is zero, see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetEstimate {
    /// The target's id in the map.
    pub id: TargetId,
    /// Estimate `[x, y, s, φ1]` (world m, m², dimensionless).
    pub x: Vector4<f64>,
    /// Marginal covariance of `x` (4×4).
    pub P: Matrix4<f64>,
}

/// Innovation of one observation against one target (or a free point), in the decoupled
/// form: position part (2) and present features (0–2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation {
    /// `ν_xy = z_xy − h_xy(x̂)`.
    pub nu_xy: Vector2<f64>,
    /// `S_xy = H P Hᵀ + R_xy`.
    pub S_xy: Matrix2<f64>,
    /// Feature innovations (entries of absent features are 0).
    pub nu_f: Vector2<f64>,
    /// Feature innovation variances (diagonal; absent features 1).
    pub S_f: Vector2<f64>,
    /// Which features are present.
    pub mask: [bool; 2],
    /// Predicted observation `h(x̂)` in the vehicle frame (x, y).
    pub z_pred: Vector2<f64>,
}

impl Innovation {
    /// Measurement dimension.
    pub fn dim(&self) -> usize {
        2 + self.mask[0] as usize + self.mask[1] as usize
    }

    /// Normalised innovation squared `νᵀ S⁻¹ ν` (`None` if `S_xy` is not PD).
    pub fn d2(&self) -> Option<f64> {
        let c = self.S_xy.cholesky()?;
        let mut d2 = self.nu_xy.dot(&c.solve(&self.nu_xy));
        for k in 0..2 {
            if self.mask[k] {
                d2 += self.nu_f[k] * self.nu_f[k] / self.S_f[k];
            }
        }
        Some(d2)
    }

    /// `ln N(ν; 0, S)` (`None` if `S` is not PD).
    pub fn log_likelihood(&self) -> Option<f64> {
        let det = self.S_xy.determinant();
        if det.is_nan() || det <= 0.0 {
            return None;
        }
        let mut logdet = det.ln();
        for k in 0..2 {
            if self.mask[k] {
                logdet += self.S_f[k].ln();
            }
        }
        let d2 = self.d2()?;
        let m = self.dim() as f64;
        Some(-0.5 * (d2 + logdet + m * (2.0 * std::f64::consts::PI).ln()))
    }
}

/// Reusable buffers of the stacked update (grown, never shrunk).
#[derive(Debug, Clone, Default)]
struct Scratch {
    C: Vec<f64>,  // n × m  (P Hᵀ)
    L: Vec<f64>,  // n × 2m ([E W])
    Rt: Vec<f64>, // 2m × n ([W E]ᵀ)
}

/// One row pair of the sparse observation matrix `H` (2 rows): columns `0..3` (pose)
/// and the target's two columns at `col`.
#[derive(Debug, Clone, Copy)]
struct HBlock {
    Hv: nalgebra::Matrix2x3<f64>,
    Ht: Matrix2<f64>,
    col: usize,
}

/// The stochastic map (see the module docs). `clone_from` reuses the target's buffers
/// when the dimensions agree (no allocation for per-frame snapshots).
#[derive(Debug)]
pub struct StochasticMap {
    params: MapParams,
    x: DVector<f64>,
    P: DMatrix<f64>,
    ids: Vec<TargetId>,
    features: Vec<Features>,
    /// First estimate of each target's position (its augmentation), for the
    /// first-estimates Jacobian (see [`MapParams::first_estimates_jacobian`]).
    first: Vec<Vector2<f64>>,
    next_id: TargetId,
    scratch: Scratch,
    /// Local-submap state (`None`: dense mode, `P` is the joint covariance; `Some`: `P` is
    /// empty and the covariance is held here, see [`LocalSubmap`]).
    local: Option<Local>,
}

/// "Not in the active set" in [`Local::pos`].
const OUT: usize = usize::MAX;

/// One row of a sparse observation matrix over the active set: `n` entries
/// `(position in A, value)`.
#[derive(Debug, Clone, Copy)]
struct SRow {
    n: usize,
    c: [usize; 6],
    v: [f64; 6],
}

impl SRow {
    fn new(entries: &[(usize, f64)]) -> Self {
        let mut r = SRow {
            n: entries.len(),
            c: [0; 6],
            v: [0.0; 6],
        };
        for (t, &(c, v)) in entries.iter().enumerate() {
            r.c[t] = c;
            r.v[t] = v;
        }
        r
    }
}

/// Covariance of the local-submap EKF (see [`LocalSubmap`]).
#[derive(Debug, Clone)]
struct Local {
    cfg: LocalSubmap,
    /// Joint covariance at the last fold (`n₀ × n₀`), shared by clones (snapshots).
    P0: std::sync::Arc<DMatrix<f64>>,
    /// State indices of the active set A, ascending (the vehicle's `0..6` first).
    idx: Vec<usize>,
    /// Position in `idx` of every state index (`OUT`: in B).
    pos: Vec<usize>,
    /// The active set at the last fold (the columns of `phi`).
    a0: Vec<usize>,
    /// State indices of B (fixed between folds, all `< n₀`).
    b: Vec<usize>,
    /// Current `P_AA`.
    Paa: DMatrix<f64>,
    /// `P_AB = phi · P⁰[a0, B]`.
    phi: DMatrix<f64>,
    /// `P_BB = P⁰_BB − P⁰[B, a0] · psi · P⁰[a0, B]`.
    psi: DMatrix<f64>,
    /// `tr P_tt` of every target at the last fold (at birth for later ones).
    tr0: Vec<f64>,
    /// Estimated work wasted on left-behind active targets since the last fold (flops).
    waste: f64,
}

impl Local {
    /// Covariance entry `(i, j)` of the joint state (`O(|A₀|²)` when both are in B).
    fn entry(&self, i: usize, j: usize) -> f64 {
        let (pi, pj) = (self.pos[i], self.pos[j]);
        let k0 = self.a0.len();
        match (pi != OUT, pj != OUT) {
            (true, true) => self.Paa[(pi, pj)],
            (true, false) => (0..k0)
                .map(|c| self.phi[(pi, c)] * self.P0[(self.a0[c], j)])
                .sum(),
            (false, true) => (0..k0)
                .map(|c| self.phi[(pj, c)] * self.P0[(self.a0[c], i)])
                .sum(),
            (false, false) => {
                let mut s = self.P0[(i, j)];
                for c in 0..k0 {
                    let pic = self.P0[(i, self.a0[c])];
                    if pic == 0.0 {
                        continue;
                    }
                    let t: f64 = (0..k0)
                        .map(|d| self.psi[(c, d)] * self.P0[(self.a0[d], j)])
                        .sum();
                    s -= pic * t;
                }
                s
            }
        }
    }

    /// The joint covariance (`n × n`), `O(|B|² |A₀|)`.
    fn materialize(&self, n: usize) -> DMatrix<f64> {
        let n0 = self.P0.nrows();
        let mut P = DMatrix::zeros(n, n);
        P.view_mut((0, 0), (n0, n0)).copy_from(&*self.P0);
        let (k0, nb, na) = (self.a0.len(), self.b.len(), self.idx.len());
        let ps = P.as_mut_slice();
        if nb > 0 {
            let MB = DMatrix::from_fn(k0, nb, |c, j| self.P0[(self.a0[c], self.b[j])]);
            let T = &self.phi * &MB;
            let psi = 0.5 * (&self.psi + self.psi.transpose());
            let U = &psi * &MB;
            let D = MB.tr_mul(&U);
            let (ds, ts) = (D.as_slice(), T.as_slice());
            for (jj, &j) in self.b.iter().enumerate() {
                let (dcol, pcol) = (&ds[jj * nb..(jj + 1) * nb], j * n);
                for (ii, &i) in self.b.iter().enumerate() {
                    ps[pcol + i] -= dcol[ii];
                }
                let tcol = &ts[jj * na..(jj + 1) * na];
                for (p, &i) in self.idx.iter().enumerate() {
                    ps[pcol + i] = tcol[p];
                    ps[i * n + j] = tcol[p];
                }
            }
        }
        let pa = self.Paa.as_slice();
        for (q, &j) in self.idx.iter().enumerate() {
            for (p, &i) in self.idx.iter().enumerate() {
                ps[j * n + i] = pa[q * na + p];
            }
        }
        P
    }

    /// Copy `src` into `self`, reusing buffers when the shapes agree.
    fn assign(&mut self, src: &Local) {
        self.cfg = src.cfg;
        self.P0 = src.P0.clone();
        self.idx.clone_from(&src.idx);
        self.pos.clone_from(&src.pos);
        self.a0.clone_from(&src.a0);
        self.b.clone_from(&src.b);
        for (d, s) in [
            (&mut self.Paa, &src.Paa),
            (&mut self.phi, &src.phi),
            (&mut self.psi, &src.psi),
        ] {
            if d.shape() == s.shape() {
                d.copy_from(s);
            } else {
                *d = s.clone();
            }
        }
        self.tr0.clone_from(&src.tr0);
        self.waste = src.waste;
    }
}

/// `d − 7σ < reach` with `σ² = σ²_pose + d² σ²_ψ + tr P_tt` (see [`LocalSubmap`]).
fn possibly_reachable(d: f64, pose_var: f64, psi_var: f64, tr: f64, reach: f64) -> bool {
    d - 7.0 * (pose_var + d * d * psi_var + tr).max(0.0).sqrt() < reach
}

impl Clone for StochasticMap {
    fn clone(&self) -> Self {
        StochasticMap {
            params: self.params,
            x: self.x.clone(),
            P: self.P.clone(),
            ids: self.ids.clone(),
            features: self.features.clone(),
            first: self.first.clone(),
            next_id: self.next_id,
            scratch: Scratch::default(),
            local: self.local.clone(),
        }
    }

    fn clone_from(&mut self, src: &Self) {
        self.params = src.params;
        if self.x.len() == src.x.len() {
            self.x.copy_from(&src.x);
            self.P.copy_from(&src.P);
        } else {
            self.x = src.x.clone();
            self.P = src.P.clone();
        }
        self.ids.clone_from(&src.ids);
        self.features.clone_from(&src.features);
        self.first.clone_from(&src.first);
        self.next_id = src.next_id;
        match (&mut self.local, &src.local) {
            (Some(d), Some(s)) => d.assign(s),
            (d, s) => *d = s.clone(),
        }
    }
}

fn finite_m<const R: usize, const C: usize>(
    m: &nalgebra::SMatrix<f64, R, C>,
    field: &str,
) -> Result<(), SlamError> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(SlamError::NonFinite {
            field: field.into(),
        })
    }
}

impl StochasticMap {
    /// A map with only the vehicle, state `x_v0` and covariance `P_v0`.
    pub fn new(
        params: MapParams,
        x_v0: Vector6<f64>,
        P_v0: Matrix6<f64>,
    ) -> Result<Self, SlamError> {
        finite_m(&x_v0, "x_v0")?;
        finite_m(&P_v0, "P_v0")?;
        for (k, s) in params.sigma_acc.iter().enumerate() {
            if !(s.is_finite() && *s >= 0.0) {
                return Err(SlamError::InvalidParameter {
                    name: format!("sigma_acc[{k}]"),
                    value: *s,
                });
            }
        }
        let Ps = 0.5 * (P_v0 + P_v0.transpose());
        if Ps.cholesky().is_none() {
            return Err(SlamError::NotPositiveDefinite {
                stage: "initial P_vv".into(),
            });
        }
        let mut x = DVector::zeros(VEHICLE_DIM);
        x.copy_from(&x_v0);
        x[2] = wrap_angle(x[2]);
        let mut P = DMatrix::zeros(VEHICLE_DIM, VEHICLE_DIM);
        P.copy_from(&Ps);
        if let Some(b) = &params.odometry_bias {
            b.validate()?;
            for a in 3..VEHICLE_DIM {
                x[a] = 0.0;
                for c in 0..VEHICLE_DIM {
                    P[(a, c)] = 0.0;
                    P[(c, a)] = 0.0;
                }
            }
            P[(SCALE_STATE, SCALE_STATE)] = b.scale_sigma.powi(2);
            P[(4, 4)] = 1.0;
            P[(GYRO_STATE, GYRO_STATE)] = b.gyro_sigma.powi(2);
        }
        if let Some(ls) = &params.local_submap {
            for (name, v) in [
                ("local_submap.reach", ls.reach),
                ("local_submap.margin", ls.margin),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(SlamError::InvalidParameter {
                        name: name.into(),
                        value: v,
                    });
                }
            }
        }
        let mut m = StochasticMap {
            params,
            x,
            P,
            ids: Vec::new(),
            features: Vec::new(),
            first: Vec::new(),
            next_id: 0,
            scratch: Scratch::default(),
            local: None,
        };
        if m.params.local_submap.is_some() {
            let P = std::mem::replace(&mut m.P, DMatrix::zeros(0, 0));
            m.init_local(P, &[]);
        }
        Ok(m)
    }

    // ---------------------------------------------------------------- local submap

    /// Whether target `k` is in the active set (always in dense mode). Associators may skip
    /// the others (see [`LocalSubmap`]).
    pub fn is_active(&self, k: usize) -> bool {
        match &self.local {
            None => true,
            Some(l) => l.pos[Self::col_of(k)] != OUT,
        }
    }

    /// Number of targets in the active set (all in dense mode).
    pub fn active_targets(&self) -> usize {
        match &self.local {
            None => self.n_targets(),
            Some(l) => (l.idx.len() - VEHICLE_DIM) / TARGET_JOINT_DIM,
        }
    }

    /// Covariance entry `(i, j)` of the joint state.
    pub fn cov_entry(&self, i: usize, j: usize) -> f64 {
        match &self.local {
            None => self.P[(i, j)],
            Some(l) => l.entry(i, j),
        }
    }

    /// The joint covariance restricted to the state indices `idx`.
    pub fn cov_sub(&self, idx: &[usize]) -> DMatrix<f64> {
        DMatrix::from_fn(idx.len(), idx.len(), |a, b| self.cov_entry(idx[a], idx[b]))
    }

    /// Start the local submap from the joint covariance `P`: the active set is the
    /// vehicle, every target possibly reachable within `reach + margin`, and `force`.
    fn init_local(&mut self, P: DMatrix<f64>, force: &[usize]) {
        let cfg = self.params.local_submap.expect("local submap configured");
        let n = P.nrows();
        let pose_var = P[(0, 0)] + P[(1, 1)];
        let psi_var = P[(2, 2)];
        let mut idx: Vec<usize> = (0..VEHICLE_DIM).collect();
        let mut b = Vec::new();
        let mut tr0 = Vec::with_capacity(self.ids.len());
        for k in 0..self.ids.len() {
            let c = Self::col_of(k);
            let tr = P[(c, c)] + P[(c + 1, c + 1)];
            tr0.push(tr);
            let d = (self.x[c] - self.x[0]).hypot(self.x[c + 1] - self.x[1]);
            if force.contains(&k)
                || possibly_reachable(d, pose_var, psi_var, tr, cfg.reach + cfg.margin)
            {
                idx.extend([c, c + 1]);
            } else {
                b.extend([c, c + 1]);
            }
        }
        let mut pos = vec![OUT; n];
        for (p, &i) in idx.iter().enumerate() {
            pos[i] = p;
        }
        let na = idx.len();
        let Paa = DMatrix::from_fn(na, na, |p, q| P[(idx[p], idx[q])]);
        self.local = Some(Local {
            cfg,
            P0: std::sync::Arc::new(P),
            a0: idx.clone(),
            idx,
            pos,
            b,
            Paa,
            phi: DMatrix::identity(na, na),
            psi: DMatrix::zeros(na, na),
            tr0,
            waste: 0.0,
        });
    }

    /// Fold the accumulated updates into the joint covariance and choose the active set
    /// again (with the targets `force` in it).
    fn fold(&mut self, force: &[usize]) {
        let l = self.local.take().expect("local mode");
        let P = l.materialize(self.dim());
        self.init_local(P, force);
    }

    /// After a prediction: fold when a target outside the active set is possibly reachable.
    fn refold_if_needed(&mut self) {
        let Some(l) = &self.local else { return };
        let pose_var = l.Paa[(0, 0)] + l.Paa[(1, 1)];
        let psi_var = l.Paa[(2, 2)];
        let dist = |c: usize| (self.x[c] - self.x[0]).hypot(self.x[c + 1] - self.x[1]);
        let need = l.b.iter().step_by(2).any(|&c| {
            let k = (c - VEHICLE_DIM) / TARGET_JOINT_DIM;
            possibly_reachable(dist(c), pose_var, psi_var, l.tr0[k], l.cfg.reach)
        });
        // ... or when the active targets out of reach + margin (left behind) have cost the
        // updates since the last fold (~4m·(|A|² − |A − stale|²) per frame, m ≈ 10) about
        // what a fold costs (|B|² |A₀| + 2n²)
        let stale = || {
            let out = l.idx[VEHICLE_DIM..]
                .iter()
                .step_by(2)
                .filter(|&&c| {
                    let p = l.pos[c];
                    let tr = l.Paa[(p, p)] + l.Paa[(p + 1, p + 1)];
                    let reach = l.cfg.reach + l.cfg.margin;
                    !possibly_reachable(dist(c), pose_var, psi_var, tr, reach)
                })
                .count();
            let na = l.idx.len() as f64;
            let kept = na - (TARGET_JOINT_DIM * out) as f64;
            40.0 * (na * na - kept * kept)
        };
        let w = if need { 0.0 } else { stale() };
        let l = self.local.as_mut().expect("local mode");
        l.waste += w;
        let (nb, k0, n) = (l.b.len() as f64, l.a0.len() as f64, self.x.len() as f64);
        if need || l.waste > nb * nb * k0 + 2.0 * n * n {
            self.fold(&[]);
        }
    }

    /// Covariance blocks `P_vv` (pose 3×3), `P_vt` (3×2) and `P_tt` (2×2) of the target
    /// whose columns start at `c`.
    fn pose_target_blocks(
        &self,
        c: usize,
    ) -> (Matrix3<f64>, nalgebra::Matrix3x2<f64>, Matrix2<f64>) {
        match &self.local {
            None => (
                self.P.fixed_view::<3, 3>(0, 0).into_owned(),
                self.P.fixed_view::<3, 2>(0, c).into_owned(),
                self.P.fixed_view::<2, 2>(c, c).into_owned(),
            ),
            Some(l) => (
                l.Paa.fixed_view::<3, 3>(0, 0).into_owned(),
                nalgebra::Matrix3x2::from_fn(|i, j| l.entry(i, c + j)),
                Matrix2::from_fn(|i, j| l.entry(c + i, c + j)),
            ),
        }
    }

    /// Pose covariance (3×3).
    fn pose_cov(&self) -> Matrix3<f64> {
        match &self.local {
            None => self.P.fixed_view::<3, 3>(0, 0).into_owned(),
            Some(l) => l.Paa.fixed_view::<3, 3>(0, 0).into_owned(),
        }
    }

    /// Stacked update on the active set (local mode): `rows` of `H` over A.
    fn local_update(
        &mut self,
        rows: &[SRow],
        nu: &DVector<f64>,
        R: &DMatrix<f64>,
        stage: &str,
    ) -> Result<(), SlamError> {
        let l = self.local.as_mut().expect("local mode");
        let na = l.idx.len();
        let m = nu.len();
        // C = P_AA Hᵀ (na × m), S = H C + R
        let mut C = DMatrix::zeros(na, m);
        for (r, row) in rows.iter().enumerate() {
            for t in 0..row.n {
                C.column_mut(r).axpy(row.v[t], &l.Paa.column(row.c[t]), 1.0);
            }
        }
        let mut S = R.clone();
        for (r, row) in rows.iter().enumerate() {
            for j in 0..m {
                let mut v = 0.0;
                for t in 0..row.n {
                    v += row.v[t] * C[(row.c[t], j)];
                }
                S[(r, j)] += v;
            }
        }
        let (S, Sinv) = symmetric_inverse(S, stage)?;
        let W = &C * &Sinv;
        let dxa = &W * nu;
        if dxa.iter().any(|v| !v.is_finite()) {
            return Err(SlamError::NonFinite {
                field: format!("{stage}: gain"),
            });
        }
        if !l.b.is_empty() {
            // HF = H φ (m × k0); x_B += P⁰[B, a0] HFᵀ S⁻¹ ν; φ ← φ − W HF; ψ += HFᵀ S⁻¹ HF
            let k0 = l.a0.len();
            let mut HF = DMatrix::zeros(m, k0);
            for (r, row) in rows.iter().enumerate() {
                for t in 0..row.n {
                    let (v, c) = (row.v[t], row.c[t]);
                    let nphi = l.phi.nrows();
                    let ph = l.phi.as_slice();
                    let hf = HF.as_mut_slice();
                    for j in 0..k0 {
                        hf[j * m + r] += v * ph[j * nphi + c];
                    }
                }
            }
            let y = HF.tr_mul(&(&Sinv * nu));
            let n0 = l.P0.nrows();
            let (p0s, xs) = (l.P0.as_slice(), self.x.as_mut_slice());
            for (c, &a) in l.a0.iter().enumerate() {
                let yc = y[c];
                if yc == 0.0 {
                    continue;
                }
                let col = &p0s[a * n0..(a + 1) * n0];
                for &i in &l.b {
                    xs[i] += col[i] * yc;
                }
            }
            l.phi.gemm(-1.0, &W, &HF, 1.0);
            let G = &Sinv * &HF;
            l.psi.gemm_tr(1.0, &HF, &G, 1.0);
        }
        for (p, &i) in l.idx.iter().enumerate() {
            self.x[i] += dxa[p];
        }
        self.x[2] = wrap_angle(self.x[2]);
        // P_AA += E Wᵀ + W Eᵀ, E = ½ W S − C (lower triangle mirrored)
        let mut E = C;
        E.gemm(0.5, &W, &S, -1.0);
        l.Paa.gemm(1.0, &E, &W.transpose(), 1.0);
        l.Paa.gemm(1.0, &W, &E.transpose(), 1.0);
        let pa = l.Paa.as_mut_slice();
        for j in 0..na {
            for i in (j + 1)..na {
                let v = 0.5 * (pa[j * na + i] + pa[i * na + j]);
                pa[j * na + i] = v;
                pa[i * na + j] = v;
            }
        }
        self.check_diag(stage)
    }

    /// The map's parameters.
    pub fn params(&self) -> &MapParams {
        &self.params
    }

    /// Joint state dimension `6 + 2N`.
    pub fn dim(&self) -> usize {
        self.x.len()
    }

    /// Number of targets `N`.
    pub fn n_targets(&self) -> usize {
        self.ids.len()
    }

    /// Target ids in state order.
    pub fn ids(&self) -> &[TargetId] {
        &self.ids
    }

    /// The joint state vector (vehicle + target positions).
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }

    /// The joint covariance `P` (vehicle + target positions); in local-submap mode it is
    /// assembled (`O(n² |A₀|)`).
    pub fn covariance(&self) -> std::borrow::Cow<'_, DMatrix<f64>> {
        match &self.local {
            None => std::borrow::Cow::Borrowed(&self.P),
            Some(l) => std::borrow::Cow::Owned(l.materialize(self.dim())),
        }
    }

    /// Vehicle state `[x, y, ψ, ẋ, ẏ, ψ̇]`.
    pub fn vehicle(&self) -> Vector6<f64> {
        self.x.fixed_rows::<6>(0).into_owned()
    }

    /// Vehicle covariance `P_vv`.
    pub fn P_vv(&self) -> Matrix6<f64> {
        match &self.local {
            None => self.P.fixed_view::<6, 6>(0, 0).into_owned(),
            Some(l) => l.Paa.fixed_view::<6, 6>(0, 0).into_owned(),
        }
    }

    /// Moves the vehicle pose estimate to `pose` `[x, y, ψ]` (the mean only; the
    /// covariance and the landmarks are kept): a pose fix found outside the filter (the
    /// re-localisation after an odometry outlier, [`crate::track::loop_closure::Relocaliser`]),
    /// to be followed by a [`predict_odometry`](Self::predict_odometry) of a zero motion with
    /// the fix's uncertainty.
    pub fn set_vehicle_pose(&mut self, pose: [f64; 3]) -> Result<(), SlamError> {
        if pose.iter().any(|v| !v.is_finite()) {
            return Err(SlamError::NonFinite {
                field: "set_vehicle_pose: pose".into(),
            });
        }
        self.x[0] = pose[0];
        self.x[1] = pose[1];
        self.x[2] = wrap_angle(pose[2]);
        Ok(())
    }

    /// Moves target `id`'s position estimate to `xy` (the mean only; the covariance is
    /// kept): a loop closure's rigid pre-alignment
    /// ([`crate::track::loop_closure::PreAlign`]).
    pub fn set_target_position(&mut self, id: TargetId, xy: [f64; 2]) -> Result<(), SlamError> {
        let k = self.index_of(id).ok_or(SlamError::UnknownTarget(id))?;
        if xy.iter().any(|v| !v.is_finite()) {
            return Err(SlamError::NonFinite {
                field: "set_target_position: xy".into(),
            });
        }
        let c = Self::col_of(k);
        self.x[c] = xy[0];
        self.x[c + 1] = xy[1];
        Ok(())
    }

    /// Vehicle pose `[x, y, ψ]` and its 3×3 covariance.
    pub fn pose(&self) -> (nalgebra::Vector3<f64>, Matrix3<f64>) {
        (self.x.fixed_rows::<3>(0).into_owned(), self.pose_cov())
    }

    /// Index of a target in state order.
    pub fn index_of(&self, id: TargetId) -> Option<usize> {
        self.ids.binary_search(&id).ok()
    }

    fn col_of(k: usize) -> usize {
        VEHICLE_DIM + TARGET_JOINT_DIM * k
    }

    /// Target estimate `[x, y, s, φ1]` with its 4×4 covariance.
    pub fn target(&self, id: TargetId) -> Option<TargetEstimate> {
        let k = self.index_of(id)?;
        Some(self.target_at(k))
    }

    /// Target estimate by state index.
    pub fn target_at(&self, k: usize) -> TargetEstimate {
        let c = Self::col_of(k);
        let f = &self.features[k];
        let mut P = Matrix4::zeros();
        let Ptt = match &self.local {
            None => self.P.fixed_view::<2, 2>(c, c).into_owned(),
            Some(l) => Matrix2::from_fn(|i, j| l.entry(c + i, c + j)),
        };
        P.fixed_view_mut::<2, 2>(0, 0).copy_from(&Ptt);
        P.fixed_view_mut::<2, 2>(2, 2).copy_from(&f.Pf);
        TargetEstimate {
            id: self.ids[k],
            x: Vector4::new(self.x[c], self.x[c + 1], f.f[0], f.f[1]),
            P,
        }
    }

    /// All targets in state order.
    pub fn targets(&self) -> impl Iterator<Item = TargetEstimate> + '_ {
        (0..self.ids.len()).map(move |k| self.target_at(k))
    }

    /// Cross-covariance between the vehicle pose and target `k`'s position (3×2).
    pub fn P_pose_target(&self, k: usize) -> nalgebra::Matrix3x2<f64> {
        self.pose_target_blocks(Self::col_of(k)).1
    }

    /// Predicted observation of target `k` in the vehicle frame, without noise.
    pub fn predict_xy(&self, k: usize) -> Vector2<f64> {
        let c = Self::col_of(k);
        let (s, co) = self.x[2].sin_cos();
        let dx = self.x[c] - self.x[0];
        let dy = self.x[c + 1] - self.x[1];
        Vector2::new(co * dx + s * dy, -s * dx + co * dy)
    }

    /// Observation model and Jacobian blocks for target `k` (eq. 5).
    fn hblock(&self, k: usize) -> (Vector2<f64>, HBlock) {
        let c = Self::col_of(k);
        let (s, co) = self.x[2].sin_cos();
        let dx = self.x[c] - self.x[0];
        let dy = self.x[c + 1] - self.x[1];
        let hx = co * dx + s * dy;
        let hy = -s * dx + co * dy;
        // ∂h/∂(x_v, y_v) = −Rᵀ, ∂h/∂ψ = (h_y, −h_x), ∂h/∂p_i = Rᵀ; with first estimates,
        // ∂h/∂ψ is taken at the target's first position estimate
        let (jx, jy) = if self.params.first_estimates_jacobian {
            let p0 = self.first[k];
            let (ex, ey) = (p0[0] - self.x[0], p0[1] - self.x[1]);
            (co * ex + s * ey, -s * ex + co * ey)
        } else {
            (hx, hy)
        };
        let Rt = Matrix2::new(co, s, -s, co);
        let Hv = nalgebra::Matrix2x3::new(-co, -s, jy, s, -co, -jx);
        (Vector2::new(hx, hy), HBlock { Hv, Ht: Rt, col: c })
    }

    /// Predicted observation `h_i(x̂)` of target `k` and `H P Hᵀ` (2×2, without `R`): the
    /// position part of `S` is this plus the observation's `R_xy`.
    pub fn predict_obs(&self, k: usize) -> (Vector2<f64>, Matrix2<f64>) {
        let (h, hb) = self.hblock(k);
        let (Pvv, Pvt, Ptt) = self.pose_target_blocks(hb.col);
        let A = hb.Hv * Pvt * hb.Ht.transpose();
        let S =
            hb.Hv * Pvv * hb.Hv.transpose() + A + A.transpose() + hb.Ht * Ptt * hb.Ht.transpose();
        (h, 0.5 * (S + S.transpose()))
    }

    /// Feature estimate `(s, φ1)` of target `k` and its 2×2 covariance.
    pub fn features_at(&self, k: usize) -> (Vector2<f64>, Matrix2<f64>) {
        (self.features[k].f, self.features[k].Pf)
    }

    /// `R` of an observation (own or default), position block and feature variances.
    pub fn obs_R(&self, z: &Observation) -> (Matrix2<f64>, Vector2<f64>) {
        let R = z.R.unwrap_or_else(|| self.params.noise.R(z.x, z.y));
        (
            R.fixed_view::<2, 2>(0, 0).into_owned(),
            Vector2::new(R[(2, 2)], R[(3, 3)]),
        )
    }

    fn feature_innovation(
        f: &Features,
        z: &Observation,
        Rf: &Vector2<f64>,
    ) -> (Vector2<f64>, Vector2<f64>, [bool; 2]) {
        let mask = z.feature_mask();
        let zf = [z.size.unwrap_or(0.0), z.phi1.unwrap_or(0.0)];
        let mut nu = Vector2::zeros();
        let mut S = Vector2::new(1.0, 1.0);
        for k in 0..2 {
            if mask[k] {
                nu[k] = zf[k] - f.f[k];
                S[k] = f.Pf[(k, k)] + Rf[k];
            }
        }
        (nu, S, mask)
    }

    /// Innovation of observation `z` against target `id` (for gating and likelihoods).
    pub fn innovation(&self, id: TargetId, z: &Observation) -> Result<Innovation, SlamError> {
        let k = self.index_of(id).ok_or(SlamError::UnknownTarget(id))?;
        Ok(self.innovation_at(k, z))
    }

    /// Innovation against the target at state index `k`.
    pub fn innovation_at(&self, k: usize, z: &Observation) -> Innovation {
        let (h, hb) = self.hblock(k);
        let (Pvv, Pvt, Ptt) = self.pose_target_blocks(hb.col);
        let A = hb.Hv * Pvt * hb.Ht.transpose();
        let (Rxy, Rf) = self.obs_R(z);
        let S_xy = hb.Hv * Pvv * hb.Hv.transpose()
            + A
            + A.transpose()
            + hb.Ht * Ptt * hb.Ht.transpose()
            + Rxy;
        let (nu_f, S_f, mask) = Self::feature_innovation(&self.features[k], z, &Rf);
        Innovation {
            nu_xy: Vector2::new(z.x, z.y) - h,
            S_xy: 0.5 * (S_xy + S_xy.transpose()),
            nu_f,
            S_f,
            mask,
            z_pred: h,
        }
    }

    /// Innovation of `z` against a free world point `p` (covariance `Pp`, uncorrelated with
    /// the map) with features `f`/`Pf` — used for tentative tracks not yet in the map.
    /// Also returns the Jacobian of `h` w.r.t. the point (`Rᵀ(ψ)`).
    pub fn innovation_point(
        &self,
        p: &Vector2<f64>,
        Pp: &Matrix2<f64>,
        f: &Vector2<f64>,
        Pf: &Matrix2<f64>,
        z: &Observation,
    ) -> (Innovation, Matrix2<f64>) {
        let (s, co) = self.x[2].sin_cos();
        let dx = p[0] - self.x[0];
        let dy = p[1] - self.x[1];
        let hx = co * dx + s * dy;
        let hy = -s * dx + co * dy;
        let Ht = Matrix2::new(co, s, -s, co);
        let Hv = nalgebra::Matrix2x3::new(-co, -s, hy, s, -co, -hx);
        let Pvv = self.pose_cov();
        let (Rxy, Rf) = self.obs_R(z);
        let S_xy = Hv * Pvv * Hv.transpose() + Ht * Pp * Ht.transpose() + Rxy;
        let feats = Features { f: *f, Pf: *Pf };
        let (nu_f, S_f, mask) = Self::feature_innovation(&feats, z, &Rf);
        let h = Vector2::new(hx, hy);
        (
            Innovation {
                nu_xy: Vector2::new(z.x, z.y) - h,
                S_xy: 0.5 * (S_xy + S_xy.transpose()),
                nu_f,
                S_f,
                mask,
                z_pred: h,
            },
            Ht,
        )
    }

    /// World position of a vehicle-frame point under the current pose estimate, and its
    /// covariance (vehicle pose uncertainty + `R_xy`, no map correlation).
    pub fn to_world(&self, z: &Observation) -> (Vector2<f64>, Matrix2<f64>) {
        let (g, Gv, Gz) = self.g_jacobians(z);
        let (Rxy, _) = self.obs_R(z);
        let Pvv = self.pose_cov();
        let Gp = Gv.fixed_view::<2, 3>(0, 0);
        let P = Gp * Pvv * Gp.transpose() + Gz * Rxy * Gz.transpose();
        (g, 0.5 * (P + P.transpose()))
    }

    // ---------------------------------------------------------------- prediction

    /// Constant-velocity prediction over `dt` seconds (eqs. 15–19): `P_vv ← F P_vv Fᵀ + Q`,
    /// `P_vi ← F P_vi`; targets are static. `dt = 0` is a no-op; `dt < 0` is an error.
    pub fn predict(&mut self, dt: f64) -> Result<(), SlamError> {
        if !(dt.is_finite() && dt >= 0.0) {
            return Err(SlamError::InvalidParameter {
                name: "dt".into(),
                value: dt,
            });
        }
        if dt == 0.0 {
            return Ok(());
        }
        if self.params.odometry_bias.is_some() {
            // states 3–5 are the odometry's biases, not velocities: no motion
            self.add_bias_walk(dt);
            return self.check_diag("predict");
        }
        let n = self.dim();
        // x_v ← F x_v
        for a in 0..3 {
            self.x[a] += dt * self.x[a + 3];
        }
        self.x[2] = wrap_angle(self.x[2]);
        if let Some(l) = &mut self.local {
            // the same on P_AA and on the vehicle rows of φ (P_vB = φ_v P⁰_{A₀B})
            let na = l.idx.len();
            for j in 0..na {
                for a in 0..3 {
                    let v = l.Paa[(a + 3, j)];
                    l.Paa[(a, j)] += dt * v;
                }
            }
            for i in 0..na {
                for a in 0..3 {
                    let v = l.Paa[(i, a + 3)];
                    l.Paa[(i, a)] += dt * v;
                }
            }
            for j in 0..l.phi.ncols() {
                for a in 0..3 {
                    let v = l.phi[(a + 3, j)];
                    l.phi[(a, j)] += dt * v;
                }
            }
            let h = 0.5 * dt * dt;
            for a in 0..3 {
                let q = self.params.sigma_acc[a].powi(2);
                l.Paa[(a, a)] += h * h * q;
                l.Paa[(a, a + 3)] += h * dt * q;
                l.Paa[(a + 3, a)] += h * dt * q;
                l.Paa[(a + 3, a + 3)] += dt * dt * q;
            }
            self.refold_if_needed();
            return self.check_diag("predict");
        }
        // P_v: ← F P_v: (rows 0..3 += dt · rows 3..6), then P_:v ← P_:v Fᵀ (cols likewise)
        for j in 0..n {
            for a in 0..3 {
                let v = self.P[(a + 3, j)];
                self.P[(a, j)] += dt * v;
            }
        }
        for i in 0..n {
            for a in 0..3 {
                let v = self.P[(i, a + 3)];
                self.P[(i, a)] += dt * v;
            }
        }
        // Q = G diag(σ²) Gᵀ, G = [dt²/2 I; dt I]
        let h = 0.5 * dt * dt;
        for a in 0..3 {
            let q = self.params.sigma_acc[a].powi(2);
            self.P[(a, a)] += h * h * q;
            self.P[(a, a + 3)] += h * dt * q;
            self.P[(a + 3, a)] += h * dt * q;
            self.P[(a + 3, a + 3)] += dt * dt * q;
        }
        self.check_diag("predict")
    }

    /// Odometry prediction: pose ← pose ⊕ (dx, dy, dψ) with Jacobians `J_v` (pose) and
    /// `J_u` (odometry): `P_pp ← J_v P_pp J_vᵀ + J_u Q J_uᵀ`, `P_p: ← J_v P_p:`. Velocity
    /// states are left unchanged. With [`OdometryBias`], the same as
    /// [`predict_odometry_over`](Self::predict_odometry_over) over a zero interval (the
    /// scale error applies, the gyro bias has no time to act).
    pub fn predict_odometry(&mut self, odo: &Odometry) -> Result<(), SlamError> {
        self.predict_odometry_over(odo, 0.0)
    }

    /// The bias random walks of [`OdometryBias`] over `dt` seconds (none without it).
    fn add_bias_walk(&mut self, dt: f64) {
        let Some(b) = self.params.odometry_bias else {
            return;
        };
        let q = [
            (SCALE_STATE, b.scale_walk.powi(2) * dt),
            (GYRO_STATE, b.gyro_walk.powi(2) * dt),
        ];
        match &mut self.local {
            Some(l) => {
                for (a, v) in q {
                    l.Paa[(a, a)] += v;
                }
            }
            None => {
                for (a, v) in q {
                    self.P[(a, a)] += v;
                }
            }
        }
    }

    /// Odometry prediction over an interval of `dt` seconds: without [`OdometryBias`] the
    /// same as [`predict_odometry`](Self::predict_odometry) (`dt` unused); with it, the
    /// pose moves by the bias-corrected odometry `((1 + s) dx, (1 + s) dy, dψ − b dt)`, the
    /// covariance by its Jacobian in the pose and the biases (`∂(x, y)/∂s = R(ψ) (dx, dy)`,
    /// `∂ψ/∂b = −dt`) and the odometry noise (`(1 + s) R(ψ)` on the displacement), plus the
    /// bias random walks. First order in the interval: the gyro bias's effect on the
    /// heading *inside* a composed interval is left out of the displacement.
    pub fn predict_odometry_over(&mut self, odo: &Odometry, dt: f64) -> Result<(), SlamError> {
        odo.validate()?;
        if !(dt.is_finite() && dt >= 0.0) {
            return Err(SlamError::InvalidParameter {
                name: "dt".into(),
                value: dt,
            });
        }
        let bias = self.params.odometry_bias.is_some();
        let psi = self.x[2];
        let (s, c) = psi.sin_cos();
        let k = if bias { 1.0 + self.x[SCALE_STATE] } else { 1.0 };
        let ux = c * odo.dx - s * odo.dy;
        let uy = s * odo.dx + c * odo.dy;
        let (wx, wy) = (k * ux, k * uy);
        let turn = if bias { self.x[GYRO_STATE] * dt } else { 0.0 };
        self.x[0] += wx;
        self.x[1] += wy;
        self.x[2] = wrap_angle(psi + odo.dpsi - turn);
        // J = I + E over the vehicle states: ψ mixes into x, y; with bias states, s into
        // x, y and b into ψ (every entry reads the old rows, see `vehicle_rows_apply`)
        let all = [
            (0, 2, -wy),
            (1, 2, wx),
            (0, SCALE_STATE, ux),
            (1, SCALE_STATE, uy),
            (2, GYRO_STATE, -dt),
        ];
        let e = if bias { &all[..] } else { &all[..2] };
        let Ju = Matrix3::new(k * c, -k * s, 0.0, k * s, k * c, 0.0, 0.0, 0.0, 1.0);
        let Qw = Ju * (0.5 * (odo.Q + odo.Q.transpose())) * Ju.transpose();
        let Pvv = match &mut self.local {
            Some(l) => {
                vehicle_rows_apply(&mut l.phi, e);
                &mut l.Paa
            }
            None => &mut self.P,
        };
        vehicle_rows_apply(Pvv, e);
        vehicle_cols_apply(Pvv, e);
        for a in 0..3 {
            for b in 0..3 {
                Pvv[(a, b)] += Qw[(a, b)];
            }
        }
        self.add_bias_walk(dt);
        self.refold_if_needed();
        self.check_diag("predict_odometry")
    }

    // ---------------------------------------------------------------- updates

    /// Update with one observation of target `id`; returns the (prior) innovation.
    pub fn update(&mut self, id: TargetId, z: &Observation) -> Result<Innovation, SlamError> {
        let mut out = self.update_batch(&[(id, *z)])?;
        Ok(out.pop().expect("one innovation"))
    }

    /// Stacked update with several `(target, observation)` pairs (each target at most once),
    /// eqs. 6–10 in Joseph form. Returns the prior innovations in input order. On error
    /// (non-finite input, unknown id, `S` or `P` not PD) the map is unchanged for input
    /// errors; a PD failure after the update is reported as an error value.
    pub fn update_batch(
        &mut self,
        obs: &[(TargetId, Observation)],
    ) -> Result<Vec<Innovation>, SlamError> {
        if obs.is_empty() {
            return Ok(Vec::new());
        }
        let mut ks = Vec::with_capacity(obs.len());
        for (j, (id, z)) in obs.iter().enumerate() {
            z.validate(&format!("update[{j}]"))?;
            let k = self.index_of(*id).ok_or(SlamError::UnknownTarget(*id))?;
            if ks.contains(&k) {
                return Err(SlamError::InvalidParameter {
                    name: format!("update[{j}]: target {id} observed twice"),
                    value: *id as f64,
                });
            }
            ks.push(k);
        }
        let innovations: Vec<Innovation> = obs
            .iter()
            .zip(&ks)
            .map(|((_, z), &k)| self.innovation_at(k, z))
            .collect();
        if ks.iter().any(|&k| !self.is_active(k)) {
            // an update of a target outside the active set: fold with it inside
            self.fold(&ks);
        }
        // --- position part: stacked joint update
        let m = 2 * obs.len();
        let mut blocks = Vec::with_capacity(obs.len());
        let mut nu = DVector::zeros(m);
        let mut R = DMatrix::zeros(m, m);
        for (b, ((_, z), &k)) in obs.iter().zip(&ks).enumerate() {
            let (_, hb) = self.hblock(k);
            blocks.push(hb);
            nu.fixed_rows_mut::<2>(2 * b)
                .copy_from(&innovations[b].nu_xy);
            let (Rxy, _) = self.obs_R(z);
            R.fixed_view_mut::<2, 2>(2 * b, 2 * b).copy_from(&Rxy);
        }
        if let Some(l) = &self.local {
            let mut rows = Vec::with_capacity(m);
            for hb in &blocks {
                let (p0, p1) = (l.pos[hb.col], l.pos[hb.col + 1]);
                for r in 0..2 {
                    rows.push(SRow::new(&[
                        (0, hb.Hv[(r, 0)]),
                        (1, hb.Hv[(r, 1)]),
                        (2, hb.Hv[(r, 2)]),
                        (p0, hb.Ht[(r, 0)]),
                        (p1, hb.Ht[(r, 1)]),
                    ]));
                }
            }
            self.local_update(&rows, &nu, &R, "update")?;
        } else {
            self.joint_update_sparse(&blocks, &nu, &R, "update")?;
        }
        // --- feature part: independent per-target filters
        for ((_, z), &k) in obs.iter().zip(&ks) {
            let (_, Rf) = self.obs_R(z);
            let mask = z.feature_mask();
            let zf = [z.size.unwrap_or(0.0), z.phi1.unwrap_or(0.0)];
            let f = &mut self.features[k];
            for a in 0..2 {
                if mask[a] {
                    // scalar update of component a, Joseph form on the 2×2 block
                    let mut h = nalgebra::RowVector2::zeros();
                    h[a] = 1.0;
                    let nu = nalgebra::Vector1::new(zf[a] - f.f[a]);
                    let r = nalgebra::Matrix1::new(Rf[a]);
                    let post =
                        crate::kalman::joseph_update(&f.f, &f.Pf, &nu, &h, &r).map_err(|_| {
                            SlamError::NotPositiveDefinite {
                                stage: "feature S".into(),
                            }
                        })?;
                    f.f = post.x;
                    f.Pf = post.p;
                }
            }
        }
        Ok(innovations)
    }

    /// Velocity / heading dead-reckoning updates (vehicle block only).
    pub fn update_dead_reckoning(&mut self, dr: &DeadReckoning) -> Result<(), SlamError> {
        dr.validate()?;
        let n = self.dim();
        if let Some((v, Rv)) = &dr.velocity {
            // h = R(ψ)ᵀ [ẋ, ẏ]
            let (s, c) = self.x[2].sin_cos();
            let (vx, vy) = (self.x[3], self.x[4]);
            let h = Vector2::new(c * vx + s * vy, -s * vx + c * vy);
            let mut H = DMatrix::zeros(2, n);
            H[(0, 2)] = h[1];
            H[(1, 2)] = -h[0];
            H[(0, 3)] = c;
            H[(0, 4)] = s;
            H[(1, 3)] = -s;
            H[(1, 4)] = c;
            let nu = DVector::from_column_slice((v - h).as_slice());
            let R = DMatrix::from_column_slice(2, 2, (0.5 * (Rv + Rv.transpose())).as_slice());
            if self.local.is_some() {
                let rows = [
                    SRow::new(&[(2, h[1]), (3, c), (4, s)]),
                    SRow::new(&[(2, -h[0]), (3, -s), (4, c)]),
                ];
                self.local_update(&rows, &nu, &R, "velocity update")?;
            } else {
                self.joint_update_dense(&H, &nu, &R, "velocity update")?;
            }
        }
        if let Some((psi, var)) = dr.heading {
            let mut H = DMatrix::zeros(1, n);
            H[(0, 2)] = 1.0;
            let nu = DVector::from_element(1, wrap_angle(psi - self.x[2]));
            let R = DMatrix::from_element(1, 1, var);
            if self.local.is_some() {
                self.local_update(&[SRow::new(&[(2, 1.0)])], &nu, &R, "heading update")?;
            } else {
                self.joint_update_dense(&H, &nu, &R, "heading update")?;
            }
        }
        Ok(())
    }

    /// Joint update with a sparse `H` made of 2-row blocks (pose + one target each).
    fn joint_update_sparse(
        &mut self,
        blocks: &[HBlock],
        nu: &DVector<f64>,
        R: &DMatrix<f64>,
        stage: &str,
    ) -> Result<(), SlamError> {
        let n = self.dim();
        let m = nu.len();
        // C = P Hᵀ (n × m)
        let mut C = std::mem::take(&mut self.scratch.C);
        C.clear();
        C.resize(n * m, 0.0);
        {
            let mut Cm = nalgebra::DMatrixViewMut::from_slice(&mut C, n, m);
            for (b, hb) in blocks.iter().enumerate() {
                for i in 0..n {
                    let pv = [self.P[(i, 0)], self.P[(i, 1)], self.P[(i, 2)]];
                    let pt = [self.P[(i, hb.col)], self.P[(i, hb.col + 1)]];
                    for r in 0..2 {
                        Cm[(i, 2 * b + r)] = hb.Hv[(r, 0)] * pv[0]
                            + hb.Hv[(r, 1)] * pv[1]
                            + hb.Hv[(r, 2)] * pv[2]
                            + hb.Ht[(r, 0)] * pt[0]
                            + hb.Ht[(r, 1)] * pt[1];
                    }
                }
            }
        }
        // S = H C + R
        let mut S = R.clone();
        {
            let Cm = nalgebra::DMatrixView::from_slice(&C, n, m);
            for (b, hb) in blocks.iter().enumerate() {
                for r in 0..2 {
                    for j in 0..m {
                        S[(2 * b + r, j)] += hb.Hv[(r, 0)] * Cm[(0, j)]
                            + hb.Hv[(r, 1)] * Cm[(1, j)]
                            + hb.Hv[(r, 2)] * Cm[(2, j)]
                            + hb.Ht[(r, 0)] * Cm[(hb.col, j)]
                            + hb.Ht[(r, 1)] * Cm[(hb.col + 1, j)];
                    }
                }
            }
        }
        let res = self.apply_gain(&C, n, S, nu, stage);
        self.scratch.C = C;
        res
    }

    /// Joint update with a dense `H` (m × n); small m only (dead reckoning).
    fn joint_update_dense(
        &mut self,
        H: &DMatrix<f64>,
        nu: &DVector<f64>,
        R: &DMatrix<f64>,
        stage: &str,
    ) -> Result<(), SlamError> {
        let n = self.dim();
        let Cm = &self.P * H.transpose();
        let S = H * &Cm + R;
        let C: Vec<f64> = Cm.as_slice().to_vec();
        self.apply_gain(&C, n, S, nu, stage)
    }

    /// Given `C = P Hᵀ` (n × m, column-major), `S` and `ν`: `x += W ν` and the Joseph-form
    /// covariance `P += E Wᵀ + W Eᵀ`, `E = ½ W S − C`, lower triangle then mirrored.
    fn apply_gain(
        &mut self,
        C: &[f64],
        n: usize,
        S: DMatrix<f64>,
        nu: &DVector<f64>,
        stage: &str,
    ) -> Result<(), SlamError> {
        let m = nu.len();
        let (S, Sinv) = symmetric_inverse(S, stage)?;
        let Cm = nalgebra::DMatrixView::from_slice(C, n, m);
        // L = [E W] (n × 2m) with W = C S⁻¹ and E = ½ W S − C;  Rt = [W E]ᵀ (2m × n),
        // so that L · Rt = E Wᵀ + W Eᵀ
        let mut L = std::mem::take(&mut self.scratch.L);
        let mut Rt = std::mem::take(&mut self.scratch.Rt);
        L.clear();
        L.resize(n * 2 * m, 0.0);
        Rt.clear();
        Rt.resize(2 * m * n, 0.0);
        {
            let mut Lm = nalgebra::DMatrixViewMut::from_slice(&mut L, n, 2 * m);
            let (mut E, mut W) = Lm.columns_range_pair_mut(0..m, m..2 * m);
            W.gemm(1.0, &Cm, &Sinv, 0.0);
            E.copy_from(&Cm);
            E.gemm(0.5, &W, &S, -1.0);
        }
        let Lm = nalgebra::DMatrixView::from_slice(&L, n, 2 * m);
        // x += W ν
        let dx = Lm.columns(m, m) * nu;
        if dx.iter().any(|v| !v.is_finite()) {
            self.scratch.L = L;
            self.scratch.Rt = Rt;
            return Err(SlamError::NonFinite {
                field: format!("{stage}: gain"),
            });
        }
        self.x += &dx;
        self.x[2] = wrap_angle(self.x[2]);
        {
            let mut Rm = nalgebra::DMatrixViewMut::from_slice(&mut Rt, 2 * m, n);
            Rm.rows_mut(0, m).tr_copy_from(&Lm.columns(m, m));
            Rm.rows_mut(m, m).tr_copy_from(&Lm.columns(0, m));
        }
        {
            let Lm = nalgebra::DMatrixView::from_slice(&L, n, 2 * m);
            let Rm = nalgebra::DMatrixView::from_slice(&Rt, 2 * m, n);
            // lower triangle by row blocks: P[r0..r1, 0..r1] += L[r0..r1, :] · Rt[:, 0..r1]
            const BS: usize = 64;
            let mut r0 = 0;
            while r0 < n {
                let r1 = (r0 + BS).min(n);
                let mut Pb = self.P.view_mut((r0, 0), (r1 - r0, r1));
                Pb.gemm(1.0, &Lm.rows(r0, r1 - r0), &Rm.columns(0, r1), 1.0);
                r0 = r1;
            }
        }
        // mirror lower → upper, in tiles (column-major storage)
        {
            const T: usize = 32;
            let data = self.P.as_mut_slice();
            let mut jb = 0;
            while jb < n {
                let mut ib = jb;
                while ib < n {
                    for j in jb..(jb + T).min(n) {
                        for i in ib.max(j + 1)..(ib + T).min(n) {
                            data[i * n + j] = data[j * n + i];
                        }
                    }
                    ib += T;
                }
                jb += T;
            }
        }
        self.scratch.L = L;
        self.scratch.Rt = Rt;
        self.check_diag(stage)?;
        if n <= self.params.full_pd_check_max_dim {
            self.check_positive_definite()?;
        }
        Ok(())
    }

    fn check_diag(&self, stage: &str) -> Result<(), SlamError> {
        let n = self.dim();
        if let Some(l) = &self.local {
            for (p, &i) in l.idx.iter().enumerate() {
                let d = l.Paa[(p, p)];
                if !d.is_finite() || d <= 0.0 {
                    return Err(SlamError::NotPositiveDefinite {
                        stage: format!("{stage}: P[{i},{i}] = {d}"),
                    });
                }
            }
            if let Some(i) = (0..n).find(|&i| !self.x[i].is_finite()) {
                return Err(SlamError::NonFinite {
                    field: format!("{stage}: x[{i}]"),
                });
            }
            return Ok(());
        }
        for i in 0..n {
            let d = self.P[(i, i)];
            if !d.is_finite() || d <= 0.0 {
                return Err(SlamError::NotPositiveDefinite {
                    stage: format!("{stage}: P[{i},{i}] = {d}"),
                });
            }
            if !self.x[i].is_finite() {
                return Err(SlamError::NonFinite {
                    field: format!("{stage}: x[{i}]"),
                });
            }
        }
        Ok(())
    }

    /// Full Cholesky check of the joint covariance (`O(n³/3)`).
    pub fn check_positive_definite(&self) -> Result<(), SlamError> {
        let P = self.covariance();
        if P.iter().any(|v| !v.is_finite()) {
            return Err(SlamError::NonFinite { field: "P".into() });
        }
        if P.into_owned().cholesky().is_none() {
            return Err(SlamError::NotPositiveDefinite {
                stage: format!("P ({}×{})", self.dim(), self.dim()),
            });
        }
        Ok(())
    }

    // ---------------------------------------------------------------- augmentation

    /// `g(x_v, z)` and its Jacobians `G_v` (2×6) and `G_z` (2×2) (eqs. 21–23).
    fn g_jacobians(
        &self,
        z: &Observation,
    ) -> (Vector2<f64>, nalgebra::Matrix2x6<f64>, Matrix2<f64>) {
        let (s, c) = self.x[2].sin_cos();
        let g = Vector2::new(self.x[0] + c * z.x - s * z.y, self.x[1] + s * z.x + c * z.y);
        let mut Gv = nalgebra::Matrix2x6::zeros();
        Gv[(0, 0)] = 1.0;
        Gv[(1, 1)] = 1.0;
        Gv[(0, 2)] = -s * z.x - c * z.y;
        Gv[(1, 2)] = c * z.x - s * z.y;
        let Gz = Matrix2::new(c, -s, s, c);
        (g, Gv, Gz)
    }

    /// Add a new target initialised from observation `z` (eqs. 21–23):
    /// `P_nn = G_v P_vv G_vᵀ + G_z R G_zᵀ`, `P_n: = G_v P_v:`. Returns its id.
    pub fn augment(&mut self, z: &Observation) -> Result<TargetId, SlamError> {
        z.validate("augment")?;
        let (g, Gv, Gz) = self.g_jacobians(z);
        let (Rxy, Rf) = self.obs_R(z);
        let n = self.dim();
        let Gp = Gv.fixed_view::<2, 3>(0, 0).into_owned();
        // P_n: = G_v P_v: (only pose rows matter: velocity columns of G_v are zero); in
        // local mode over A, and the new rows of φ are G_v φ_v
        let Pn = match &self.local {
            None => Gp * self.P.rows(0, 3),   // 2 × n
            Some(l) => Gp * l.Paa.rows(0, 3), // 2 × |A|
        };
        let Pvv = self.pose_cov();
        let Pnn = Gp * Pvv * Gp.transpose() + Gz * Rxy * Gz.transpose();
        let Pnn = 0.5 * (Pnn + Pnn.transpose());
        if Pnn.iter().chain(Pn.iter()).any(|v| !v.is_finite())
            || Pnn.determinant().is_nan()
            || Pnn.determinant() <= 0.0
        {
            return Err(SlamError::NotPositiveDefinite {
                stage: "augment: P_nn".into(),
            });
        }
        let x = std::mem::replace(&mut self.x, DVector::zeros(0));
        let mut x = x.resize_vertically(n + 2, 0.0);
        x[n] = g[0];
        x[n + 1] = g[1];
        self.x = x;
        if let Some(l) = &mut self.local {
            let na = l.idx.len();
            let Paa = std::mem::replace(&mut l.Paa, DMatrix::zeros(0, 0));
            let mut Paa = Paa.resize(na + 2, na + 2, 0.0);
            for j in 0..na {
                for r in 0..2 {
                    Paa[(na + r, j)] = Pn[(r, j)];
                    Paa[(j, na + r)] = Pn[(r, j)];
                }
            }
            Paa.fixed_view_mut::<2, 2>(na, na).copy_from(&Pnn);
            l.Paa = Paa;
            let phin = Gp * l.phi.rows(0, 3);
            let k0 = l.phi.ncols();
            let phi = std::mem::replace(&mut l.phi, DMatrix::zeros(0, 0));
            let mut phi = phi.resize_vertically(na + 2, 0.0);
            for c in 0..k0 {
                phi[(na, c)] = phin[(0, c)];
                phi[(na + 1, c)] = phin[(1, c)];
            }
            l.phi = phi;
            l.idx.extend([n, n + 1]);
            l.pos.extend([na, na + 1]);
            l.tr0.push(Pnn.trace());
        } else {
            let P = std::mem::replace(&mut self.P, DMatrix::zeros(0, 0));
            let mut P = P.resize(n + 2, n + 2, 0.0);
            for j in 0..n {
                P[(n, j)] = Pn[(0, j)];
                P[(n + 1, j)] = Pn[(1, j)];
                P[(j, n)] = Pn[(0, j)];
                P[(j, n + 1)] = Pn[(1, j)];
            }
            P.fixed_view_mut::<2, 2>(n, n).copy_from(&Pnn);
            self.P = P;
        }
        let mask = z.feature_mask();
        let zf = [z.size.unwrap_or(0.0), z.phi1.unwrap_or(0.0)];
        let mut f = Vector2::zeros();
        let mut Pf = Matrix2::zeros();
        for a in 0..2 {
            if mask[a] {
                f[a] = zf[a];
                Pf[(a, a)] = Rf[a];
            } else {
                Pf[(a, a)] = self.params.feature_prior_var[a];
            }
        }
        self.features.push(Features { f, Pf });
        self.first.push(g);
        let id = self.next_id;
        self.next_id += 1;
        self.ids.push(id);
        Ok(id)
    }

    /// Remove a target (its rows and columns).
    pub fn remove(&mut self, id: TargetId) -> Result<(), SlamError> {
        self.remove_many(&[id])
    }

    /// Fuses target pairs known to be one landmark (loop closure): for every
    /// `(keep, drop)` the linear constraint `x_keep − x_drop = 0` with noise `var` per
    /// axis, all in one stacked update over the joint state (the correction reaches the
    /// vehicle and every correlated target; exact, the constraint is linear), then the
    /// `drop` targets are removed. `keep` keeps its features. On an input error (unknown
    /// or repeated id, `var` not > 0) the map is unchanged.
    pub fn merge_targets(
        &mut self,
        pairs: &[(TargetId, TargetId)],
        var: f64,
    ) -> Result<(), SlamError> {
        if pairs.is_empty() {
            return Ok(());
        }
        if !(var.is_finite() && var > 0.0) {
            return Err(SlamError::InvalidParameter {
                name: "merge_targets: var".into(),
                value: var,
            });
        }
        let mut ks: Vec<usize> = Vec::with_capacity(2 * pairs.len());
        for &(a, b) in pairs {
            for id in [a, b] {
                let k = self.index_of(id).ok_or(SlamError::UnknownTarget(id))?;
                if ks.contains(&k) {
                    return Err(SlamError::InvalidParameter {
                        name: format!("merge_targets: target {id} named twice"),
                        value: id as f64,
                    });
                }
                ks.push(k);
            }
        }
        if ks.iter().any(|&k| !self.is_active(k)) {
            self.fold(&ks);
        }
        let m = 2 * pairs.len();
        let mut nu = DVector::zeros(m);
        let R = DMatrix::from_diagonal_element(m, m, var);
        let cols: Vec<(usize, usize)> = ks
            .chunks(2)
            .map(|c| (Self::col_of(c[0]), Self::col_of(c[1])))
            .collect();
        for (b, &(ck, cd)) in cols.iter().enumerate() {
            for r in 0..2 {
                nu[2 * b + r] = self.x[cd + r] - self.x[ck + r];
            }
        }
        if let Some(l) = &self.local {
            let mut rows = Vec::with_capacity(m);
            for &(ck, cd) in &cols {
                for r in 0..2 {
                    rows.push(SRow::new(&[(l.pos[ck + r], 1.0), (l.pos[cd + r], -1.0)]));
                }
            }
            self.local_update(&rows, &nu, &R, "merge")?;
        } else {
            let mut H = DMatrix::zeros(m, self.dim());
            for (b, &(ck, cd)) in cols.iter().enumerate() {
                for r in 0..2 {
                    H[(2 * b + r, ck + r)] = 1.0;
                    H[(2 * b + r, cd + r)] = -1.0;
                }
            }
            self.joint_update_dense(&H, &nu, &R, "merge")?;
        }
        let drop: Vec<TargetId> = pairs.iter().map(|p| p.1).collect();
        self.remove_many(&drop)
    }

    /// Remove several targets at once (one materialisation of the covariance).
    pub fn remove_many(&mut self, ids: &[TargetId]) -> Result<(), SlamError> {
        let mut ks = Vec::with_capacity(ids.len());
        for &id in ids {
            ks.push(self.index_of(id).ok_or(SlamError::UnknownTarget(id))?);
        }
        ks.sort_unstable();
        ks.dedup();
        if let Some(l) = self.local.take() {
            self.P = l.materialize(self.dim());
        }
        for &k in ks.iter().rev() {
            let c = Self::col_of(k);
            let x = std::mem::replace(&mut self.x, DVector::zeros(0));
            self.x = x.remove_rows(c, 2);
            let P = std::mem::replace(&mut self.P, DMatrix::zeros(0, 0));
            self.P = P.remove_rows(c, 2).remove_columns(c, 2);
            self.ids.remove(k);
            self.features.remove(k);
            self.first.remove(k);
        }
        if self.params.local_submap.is_some() {
            let P = std::mem::replace(&mut self.P, DMatrix::zeros(0, 0));
            self.init_local(P, &[]);
        }
        Ok(())
    }

    /// Overwrite the joint covariance (tests and tools). Must be `dim × dim`.
    pub fn set_covariance(&mut self, P: DMatrix<f64>) -> Result<(), SlamError> {
        if P.nrows() != self.dim() || P.ncols() != self.dim() {
            return Err(SlamError::InvalidParameter {
                name: "P dimension".into(),
                value: P.nrows() as f64,
            });
        }
        if P.iter().any(|v| !v.is_finite()) {
            return Err(SlamError::NonFinite { field: "P".into() });
        }
        if self.params.local_submap.is_some() {
            self.init_local(P, &[]);
        } else {
            self.P = P;
        }
        Ok(())
    }
}

/// The innovation covariance symmetrised, checked finite and positive definite, and its
/// inverse (Cholesky): the one guard the dense and the local-submap updates share.
fn symmetric_inverse(
    S: DMatrix<f64>,
    stage: &str,
) -> Result<(DMatrix<f64>, DMatrix<f64>), SlamError> {
    crate::kalman::symmetric_inverse(S).map_err(|e| match e {
        crate::kalman::KalmanError::NonFinite => SlamError::NonFinite {
            field: format!("{stage}: S"),
        },
        _ => SlamError::NotPositiveDefinite {
            stage: format!("{stage}: innovation covariance S"),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::slam::{Observation, SlamError};
    use approx_eq::close;

    mod approx_eq {
        pub fn close(a: f64, b: f64, tol: f64) -> bool {
            (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
        }
    }

    fn map0() -> StochasticMap {
        let x0 = Vector6::new(1.0, 2.0, 0.3, 0.5, -0.2, 0.01);
        let P0 = Matrix6::from_diagonal(&Vector6::new(0.01, 0.02, 0.001, 0.04, 0.05, 0.0001));
        StochasticMap::new(MapParams::default(), x0, P0).unwrap()
    }

    fn obs(x: f64, y: f64) -> Observation {
        let mut R = Matrix4::zeros();
        R[(0, 0)] = 0.01;
        R[(1, 1)] = 0.02;
        R[(0, 1)] = 0.003;
        R[(1, 0)] = 0.003;
        R[(2, 2)] = 0.04;
        R[(3, 3)] = 0.001;
        Observation::xy(x, y)
            .with_features(Some(0.3), Some(0.2))
            .with_R(R)
    }

    /// Dense reference EKF over the full `[x_v, x, y, s, φ]` state (features inside P).
    fn dense_ref(map: &StochasticMap) -> (DVector<f64>, DMatrix<f64>) {
        let n = map.dim();
        let N = map.n_targets();
        let nf = 6 + 4 * N;
        let mut x = DVector::zeros(nf);
        let mut P = DMatrix::zeros(nf, nf);
        let idx = |i: usize| {
            if i < 6 {
                i
            } else {
                6 + 4 * ((i - 6) / 2) + (i - 6) % 2
            }
        };
        for i in 0..n {
            x[idx(i)] = map.x[i];
            for j in 0..n {
                P[(idx(i), idx(j))] = map.P[(i, j)];
            }
        }
        for k in 0..N {
            let b = 6 + 4 * k + 2;
            x[b] = map.features[k].f[0];
            x[b + 1] = map.features[k].f[1];
            P.view_mut((b, b), (2, 2)).copy_from(&map.features[k].Pf);
        }
        (x, P)
    }

    #[test]
    fn wrap() {
        use std::f64::consts::PI;
        assert!(close(wrap_angle(3.0 * PI), PI, 1e-12));
        assert!(close(wrap_angle(-3.0 * PI / 2.0), PI / 2.0, 1e-12));
        assert_eq!(wrap_angle(0.5), 0.5);
        assert!(close(wrap_angle(-PI), PI, 1e-12));
        assert!(wrap_angle(1e6).abs() <= PI);
    }

    #[test]
    fn predict_matches_hand_computed() {
        let mut m = map0();
        let dt = 2.0;
        let P_before = m.P_vv();
        m.predict(dt).unwrap();
        let v = m.vehicle();
        assert!(close(v[0], 1.0 + 2.0 * 0.5, 1e-12));
        assert!(close(v[1], 2.0 - 0.4, 1e-12));
        assert!(close(v[2], 0.3 + 0.02, 1e-12));
        let mut F = Matrix6::identity();
        for a in 0..3 {
            F[(a, a + 3)] = dt;
        }
        let mut G = nalgebra::Matrix6x3::zeros();
        for a in 0..3 {
            G[(a, a)] = dt * dt / 2.0;
            G[(a + 3, a)] = dt;
        }
        let s = MapParams::default().sigma_acc;
        let Q =
            G * Matrix3::from_diagonal(&nalgebra::Vector3::new(
                s[0] * s[0],
                s[1] * s[1],
                s[2] * s[2],
            )) * G.transpose();
        let want = F * P_before * F.transpose() + Q;
        assert!((m.P_vv() - want).abs().max() < 1e-14);
        assert!(m.predict(-1.0).is_err());
        assert!(m.predict(f64::NAN).is_err());
    }

    #[test]
    fn predict_cross_covariance_is_F_P_vi() {
        let mut m = map0();
        m.augment(&obs(3.0, 1.0)).unwrap();
        let Pvi = m.P.fixed_view::<6, 2>(0, 6).into_owned();
        m.predict(0.5).unwrap();
        let mut F = Matrix6::identity();
        for a in 0..3 {
            F[(a, a + 3)] = 0.5;
        }
        assert!((m.P.fixed_view::<6, 2>(0, 6) - F * Pvi).abs().max() < 1e-14);
        assert!(
            (m.P.fixed_view::<2, 6>(6, 0) - (F * Pvi).transpose())
                .abs()
                .max()
                < 1e-14
        );
    }

    #[test]
    fn augment_matches_hand_computed() {
        let mut m = map0();
        let z = obs(3.0, 1.0);
        let id = m.augment(&z).unwrap();
        assert_eq!(id, 0);
        let (s, c) = 0.3f64.sin_cos();
        let t = m.target(id).unwrap();
        assert!(close(t.x[0], 1.0 + c * 3.0 - s * 1.0, 1e-12));
        assert!(close(t.x[1], 2.0 + s * 3.0 + c * 1.0, 1e-12));
        assert!(close(t.x[2], 0.3, 1e-12) && close(t.x[3], 0.2, 1e-12));
        // P_nn by hand: diag pose variances 0.01, 0.02, 0.001
        let gpx = -s * 3.0 - c * 1.0;
        let gpy = c * 3.0 - s * 1.0;
        let Rz = Matrix2::new(0.01, 0.003, 0.003, 0.02);
        let Gz = Matrix2::new(c, -s, s, c);
        let GRG = Gz * Rz * Gz.transpose();
        let p00 = 0.01 + gpx * gpx * 0.001 + GRG[(0, 0)];
        let p11 = 0.02 + gpy * gpy * 0.001 + GRG[(1, 1)];
        let p01 = gpx * gpy * 0.001 + GRG[(0, 1)];
        assert!(close(t.P[(0, 0)], p00, 1e-12));
        assert!(close(t.P[(1, 1)], p11, 1e-12));
        assert!(close(t.P[(0, 1)], p01, 1e-12));
        assert!(close(t.P[(2, 2)], 0.04, 1e-12));
        // cross covariance with the vehicle: P_nv = G_v P_vv
        assert!(close(m.P[(6, 0)], 0.01, 1e-12));
        assert!(close(m.P[(6, 2)], gpx * 0.001, 1e-12));
        assert!(close(m.P[(7, 2)], gpy * 0.001, 1e-12));
        assert_eq!(m.P[(6, 3)], 0.0);
        m.check_positive_definite().unwrap();
        // a second target correlates with the first through the vehicle
        let id2 = m.augment(&obs(-1.0, 2.0)).unwrap();
        assert_eq!(id2, 1);
        assert!(m.P[(8, 6)].abs() > 0.0);
        assert!((m.P.clone() - m.P.transpose()).abs().max() == 0.0);
    }

    #[test]
    fn observation_of_augmented_target_reproduces_z() {
        let mut m = map0();
        let z = obs(3.0, -1.5);
        let id = m.augment(&z).unwrap();
        let inn = m.innovation(id, &z).unwrap();
        assert!(inn.nu_xy.norm() < 1e-12);
        assert!(inn.nu_f.norm() < 1e-12);
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let mut m = map0();
        let id = m.augment(&obs(3.0, 1.0)).unwrap();
        let k = m.index_of(id).unwrap();
        let (h0, hb) = m.hblock(k);
        let eps = 1e-6;
        // H w.r.t. pose (cols 0..3) and target (cols 6, 7)
        for (col, dcol) in [
            (0usize, None),
            (1, None),
            (2, None),
            (6, Some(0usize)),
            (7, Some(1)),
        ] {
            let mut mp = m.clone();
            mp.x[col] += eps;
            let (h1, _) = mp.hblock(k);
            let num = (h1 - h0) / eps;
            let ana = match dcol {
                None => hb.Hv.column(col).into_owned(),
                Some(c) => hb.Ht.column(c).into_owned(),
            };
            assert!((num - ana).norm() < 1e-5, "H column {col}: {num} vs {ana}");
        }
        // G_v and G_z of the augmentation
        let z = obs(2.0, -0.7);
        let (g0, Gv, Gz) = m.g_jacobians(&z);
        for col in 0..3 {
            let mut mp = m.clone();
            mp.x[col] += eps;
            let (g1, _, _) = mp.g_jacobians(&z);
            assert!(
                ((g1 - g0) / eps - Gv.column(col)).norm() < 1e-5,
                "G_v column {col}"
            );
        }
        for c in 0..2 {
            let mut zp = z;
            if c == 0 {
                zp.x += eps
            } else {
                zp.y += eps
            }
            let (g1, _, _) = m.g_jacobians(&zp);
            assert!(
                ((g1 - g0) / eps - Gz.column(c)).norm() < 1e-5,
                "G_z column {c}"
            );
        }
    }

    #[test]
    fn update_matches_dense_joseph_reference() {
        let mut m = map0();
        m.augment(&obs(3.0, 1.0)).unwrap();
        m.augment(&obs(2.0, -2.0)).unwrap();
        m.predict(1.0).unwrap();
        let (x_ref, P_ref) = dense_ref(&m);
        let zs = [(0u64, obs(2.9, 1.2)), (1u64, obs(2.1, -1.8))];
        // dense reference EKF in the full 4-dim target layout, Joseph form, explicit H
        let nf = x_ref.len();
        let mut H = DMatrix::zeros(8, nf);
        let mut nu = DVector::zeros(8);
        let mut R = DMatrix::zeros(8, 8);
        for (b, (id, z)) in zs.iter().enumerate() {
            let k = m.index_of(*id).unwrap();
            let (h, hb) = m.hblock(k);
            let col = 6 + 4 * k;
            for r in 0..2 {
                for a in 0..3 {
                    H[(4 * b + r, a)] = hb.Hv[(r, a)];
                }
                for a in 0..2 {
                    H[(4 * b + r, col + a)] = hb.Ht[(r, a)];
                }
            }
            H[(4 * b + 2, col + 2)] = 1.0;
            H[(4 * b + 3, col + 3)] = 1.0;
            nu[4 * b] = z.x - h[0];
            nu[4 * b + 1] = z.y - h[1];
            nu[4 * b + 2] = z.size.unwrap() - x_ref[col + 2];
            nu[4 * b + 3] = z.phi1.unwrap() - x_ref[col + 3];
            let mut Rz = z.R.unwrap();
            Rz[(0, 2)] = 0.0; // the decoupled filter drops position-feature cross terms
            R.view_mut((4 * b, 4 * b), (4, 4)).copy_from(&Rz);
        }
        let S = &H * &P_ref * H.transpose() + &R;
        let W = &P_ref * H.transpose() * S.clone().try_inverse().unwrap();
        let x_want = &x_ref + &W * &nu;
        let IWH = DMatrix::identity(nf, nf) - &W * &H;
        let P_want = &IWH * &P_ref * IWH.transpose() + &W * &R * W.transpose();
        m.update_batch(&zs).unwrap();
        let (x_got, P_got) = dense_ref(&m);
        assert!((x_got - x_want).abs().max() < 1e-10);
        assert!((P_got - P_want).abs().max() < 1e-10, "P differs");
    }

    #[test]
    fn joseph_keeps_P_symmetric_psd_over_many_updates() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let mut m = map0();
        for _ in 0..6 {
            let z = obs(rng.gen_range(1.0..4.0), rng.gen_range(-2.0..2.0));
            m.augment(&z).unwrap();
        }
        for _ in 0..200 {
            m.predict(0.2).unwrap();
            let ids: Vec<_> = m.ids().to_vec();
            let zs: Vec<_> = ids
                .iter()
                .map(|&id| {
                    let p = m.predict_xy(m.index_of(id).unwrap());
                    (
                        id,
                        obs(
                            p[0] + rng.gen_range(-0.05..0.05),
                            p[1] + rng.gen_range(-0.05..0.05),
                        ),
                    )
                })
                .collect();
            m.update_batch(&zs).unwrap();
            assert_eq!(m.P, m.P.transpose());
            m.check_positive_definite().unwrap();
        }
        let eig = m.P.clone().symmetric_eigen();
        assert!(eig.eigenvalues.min() > 0.0);
    }

    #[test]
    fn nan_observation_is_rejected_and_state_unchanged() {
        let mut m = map0();
        let id = m.augment(&obs(3.0, 1.0)).unwrap();
        let (x0, P0) = (m.x.clone(), m.P.clone());
        let bad = Observation::xy(f64::NAN, 1.0);
        match m.update(id, &bad) {
            Err(SlamError::NonFinite { field }) => assert!(field.contains(".x"), "{field}"),
            other => panic!("expected NonFinite, got {other:?}"),
        }
        assert!(m.augment(&Observation::xy(1.0, f64::INFINITY)).is_err());
        let mut badR = obs(1.0, 1.0);
        badR.R.as_mut().unwrap()[(1, 1)] = f64::NAN;
        assert!(m.update(id, &badR).is_err());
        assert_eq!(m.x, x0);
        assert_eq!(m.P, P0);
        assert_eq!(m.n_targets(), 1);
        assert!(matches!(
            m.update(99, &obs(1.0, 1.0)),
            Err(SlamError::UnknownTarget(99))
        ));
    }

    #[test]
    fn non_pd_covariance_is_an_error_not_nan() {
        let mut m = map0();
        m.augment(&obs(3.0, 1.0)).unwrap();
        // make P indefinite: strong negative eigenvalue in the target block
        let mut P = m.P.clone();
        P[(6, 6)] = -5.0;
        m.set_covariance(P).unwrap();
        assert!(matches!(
            m.check_positive_definite(),
            Err(SlamError::NotPositiveDefinite { .. })
        ));
        let r = m.update(0, &obs(3.0, 1.0));
        assert!(
            matches!(r, Err(SlamError::NotPositiveDefinite { .. })),
            "{r:?}"
        );
        assert!(m.x.iter().all(|v| v.is_finite()));
        // a negative R is caught through S
        let mut m = map0();
        m.augment(&obs(3.0, 1.0)).unwrap();
        let mut z = obs(3.0, 1.0);
        z.R.as_mut().unwrap()[(0, 0)] = -10.0;
        assert!(matches!(
            m.update(0, &z),
            Err(SlamError::NotPositiveDefinite { .. })
        ));
        assert!(
            StochasticMap::new(MapParams::default(), Vector6::zeros(), -Matrix6::identity())
                .is_err()
        );
    }

    #[test]
    fn heading_update_wraps_angle() {
        use std::f64::consts::PI;
        let x0 = Vector6::new(0.0, 0.0, PI - 0.01, 0.0, 0.0, 0.0);
        let mut m =
            StochasticMap::new(MapParams::default(), x0, Matrix6::identity() * 0.1).unwrap();
        // measured heading just across the ±π seam: innovation must be +0.02, not −2π + 0.02
        m.update_dead_reckoning(&DeadReckoning {
            heading: Some((-PI + 0.01, 0.1)),
            velocity: None,
        })
        .unwrap();
        let psi = m.vehicle()[2];
        assert!(psi.abs() > PI - 0.011, "psi = {psi}");
        // equal variances: the estimate lands on the seam (±π)
        assert!(close(wrap_angle(psi - PI), 0.0, 1e-9));
        // predict across the seam keeps ψ wrapped
        let x0 = Vector6::new(0.0, 0.0, PI - 0.01, 0.0, 0.0, 0.1);
        let mut m =
            StochasticMap::new(MapParams::default(), x0, Matrix6::identity() * 0.1).unwrap();
        m.predict(1.0).unwrap();
        assert!(close(m.vehicle()[2], -PI + 0.09, 1e-9));
    }

    fn bias_params(local: bool) -> MapParams {
        MapParams {
            odometry_bias: Some(OdometryBias {
                scale_sigma: 0.03,
                gyro_sigma: 0.005,
                scale_walk: 1e-4,
                gyro_walk: 2e-5,
            }),
            local_submap: local.then_some(LocalSubmap {
                reach: 1e3,
                margin: 0.0,
            }),
            ..Default::default()
        }
    }

    /// The bias-aware odometry model, written independently of the filter: the state after
    /// `pose ⊕ ((1 + s) dx, (1 + s) dy, dψ − b dt)` for odometry `u = (dx, dy, dψ)`.
    fn biased_motion(x: &DVector<f64>, u: [f64; 3], dt: f64) -> DVector<f64> {
        let mut y = x.clone();
        let (s, c) = x[2].sin_cos();
        let k = 1.0 + x[SCALE_STATE];
        y[0] += k * (c * u[0] - s * u[1]);
        y[1] += k * (s * u[0] + c * u[1]);
        y[2] = x[2] + u[2] - x[GYRO_STATE] * dt;
        y
    }

    /// With bias estimation, the odometry prediction's mean is the bias-corrected motion and
    /// its covariance `J P Jᵀ + J_u Q J_uᵀ + walks`, with `J` and `J_u` the model's Jacobians
    /// by central differences (the filter's are analytic), on a map with two targets and a
    /// dense, correlated covariance; the local-submap EKF gives the same.
    #[test]
    fn odometry_bias_prediction_matches_the_models_jacobians() {
        for local in [false, true] {
            let x0 = Vector6::new(1.0, 2.0, 0.3, 7.0, 7.0, 7.0);
            let mut m = StochasticMap::new(bias_params(local), x0, Matrix6::identity()).unwrap();
            // the bias states start at 0 with the priors, whatever x_v0 / P_v0 say
            assert_eq!([m.x[3], m.x[4], m.x[5]], [0.0, 0.0, 0.0]);
            assert_eq!(m.P_vv()[(SCALE_STATE, SCALE_STATE)], 0.03f64.powi(2));
            assert_eq!(m.P_vv()[(GYRO_STATE, GYRO_STATE)], 0.005f64.powi(2));
            assert_eq!(m.P_vv()[(0, SCALE_STATE)], 0.0);
            m.augment(&obs(3.0, 1.0)).unwrap();
            m.augment(&obs(-2.0, 4.0)).unwrap();
            let n = m.dim();
            let A = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 * 0.01 - 0.05);
            let P0 = &A * A.transpose() + DMatrix::identity(n, n) * 1e-3;
            m.set_covariance(P0.clone()).unwrap();
            let mut x = m.state().clone();
            x[SCALE_STATE] = 0.02;
            x[GYRO_STATE] = -0.004;
            m.x = x.clone();
            let (u, dt) = ([1.0, 0.3, 0.1], 0.7);
            let Q = Matrix3::new(2e-3, 1e-4, 0.0, 1e-4, 1e-3, 2e-5, 0.0, 2e-5, 5e-4);
            let odo = Odometry {
                dx: u[0],
                dy: u[1],
                dpsi: u[2],
                Q,
            };
            m.predict_odometry_over(&odo, dt).unwrap();
            let want_x = biased_motion(&x, u, dt);
            assert!((m.state() - &want_x).abs().max() < 1e-12, "local {local}");
            let h = 1e-6;
            let J = DMatrix::from_fn(n, n, |i, j| {
                let (mut a, mut b) = (x.clone(), x.clone());
                a[j] += h;
                b[j] -= h;
                (biased_motion(&a, u, dt)[i] - biased_motion(&b, u, dt)[i]) / (2.0 * h)
            });
            let Ju = Matrix3::from_fn(|i, j| {
                let (mut a, mut b) = (u, u);
                a[j] += h;
                b[j] -= h;
                (biased_motion(&x, a, dt)[i] - biased_motion(&x, b, dt)[i]) / (2.0 * h)
            });
            let mut want = &J * &P0 * J.transpose();
            let add = Ju * Q * Ju.transpose();
            for a in 0..3 {
                for b in 0..3 {
                    want[(a, b)] += add[(a, b)];
                }
            }
            want[(SCALE_STATE, SCALE_STATE)] += 1e-8 * dt;
            want[(GYRO_STATE, GYRO_STATE)] += 4e-10 * dt;
            let got = m.covariance().into_owned();
            assert!(
                (&got - &want).abs().max() < 1e-9,
                "local {local}: {}",
                (&got - &want).abs().max()
            );
            // without odometry the vehicle does not move (states 3–5 are biases): walks only
            let before = m.state().clone();
            m.predict(2.0).unwrap();
            assert_eq!(m.state(), &before);
            let after = m.covariance().into_owned();
            assert!(
                (after[(GYRO_STATE, GYRO_STATE)] - got[(GYRO_STATE, GYRO_STATE)] - 8e-10).abs()
                    < 1e-15
            );
            assert_eq!(after[(0, 0)], got[(0, 0)]);
        }
    }

    /// A vehicle circling (10 m radius, 1 m per 0.5 s step) inside a ring of 12 landmarks
    /// (16 m radius, seen within 12 m, noise-free sightings) for 600 steps, with a wheel
    /// odometry that under-reports by `s_true` and a gyro biased by `b_of(step)` rad/s
    /// (otherwise noise-free); no sightings from step `dr_from` on (dead reckoning). The
    /// final map and the final position error.
    fn ring_run(
        params: MapParams,
        s_true: f64,
        b_of: &dyn Fn(usize) -> f64,
        dr_from: usize,
    ) -> (StochasticMap, f64) {
        let dt = 0.5;
        let lms: Vec<[f64; 2]> = (0..12)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 12.0;
                [16.0 * a.cos(), 16.0 * a.sin()]
            })
            .collect();
        let x0 = Vector6::new(10.0, 0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0);
        let P0 = Matrix6::from_diagonal(&Vector6::new(1e-6, 1e-6, 1e-8, 1e-6, 1e-6, 1e-6));
        let mut m = StochasticMap::new(params, x0, P0).unwrap();
        let mut truth = [10.0, 0.0, std::f64::consts::FRAC_PI_2];
        let mut ids: Vec<Option<TargetId>> = vec![None; lms.len()];
        let R = Matrix4::from_diagonal(&nalgebra::Vector4::new(1e-4, 1e-4, 1.0, 1.0));
        for step in 0..600 {
            // true motion: 1 m forward, a turn that keeps a 10 m circle
            let (dx, dpsi) = (1.0, 0.1);
            let (sn, cs) = truth[2].sin_cos();
            truth = [truth[0] + cs * dx, truth[1] + sn * dx, truth[2] + dpsi];
            let odo = Odometry {
                dx: dx / (1.0 + s_true),
                dy: 0.0,
                dpsi: dpsi + b_of(step) * dt,
                Q: Matrix3::from_diagonal(&nalgebra::Vector3::new(1e-4, 1e-4, 1e-6)),
            };
            m.predict_odometry_over(&odo, dt).unwrap();
            if step >= dr_from {
                continue;
            }
            let (sn, cs) = truth[2].sin_cos();
            for (k, l) in lms.iter().enumerate() {
                let (ex, ey) = (l[0] - truth[0], l[1] - truth[1]);
                let z = Observation::xy(cs * ex + sn * ey, -sn * ex + cs * ey).with_R(R);
                if z.x.hypot(z.y) > 12.0 {
                    continue;
                }
                match ids[k] {
                    Some(id) => {
                        m.update(id, &z).unwrap();
                    }
                    None => ids[k] = Some(m.augment(&z).unwrap()),
                }
            }
        }
        let v = m.vehicle();
        (m, (v[0] - truth[0]).hypot(v[1] - truth[1]))
    }

    /// The ring of [`ring_run`] with a 2.5 % under-reporting odometry and a 0.2 °/s gyro
    /// bias: the filter with bias states recovers both within 3σ and 10 % of their size,
    /// and after the last 60 s of dead reckoning (no landmarks) it is much closer to the
    /// truth than the filter without them.
    #[test]
    fn odometry_bias_is_estimated_from_landmarks() {
        let (s_true, b_true) = (0.025, 0.2f64.to_radians());
        let run = |params: MapParams| ring_run(params, s_true, &|_| b_true, 480);
        let (m, err_bias) = run(bias_params(false));
        let (x, P) = (m.vehicle(), m.P_vv());
        let (es, eb) = (x[SCALE_STATE] - s_true, x[GYRO_STATE] - b_true);
        let (ss, sb) = (
            P[(SCALE_STATE, SCALE_STATE)].sqrt(),
            P[(GYRO_STATE, GYRO_STATE)].sqrt(),
        );
        assert!(
            es.abs() < 3.0 * ss.max(1e-4) && es.abs() < 0.1 * s_true,
            "scale {} ± {ss}",
            x[SCALE_STATE]
        );
        assert!(
            eb.abs() < 3.0 * sb.max(1e-6) && eb.abs() < 0.1 * b_true,
            "gyro {} ± {sb}",
            x[GYRO_STATE]
        );
        let (_, err_plain) = run(MapParams::default());
        assert!(
            err_bias < 0.2 * err_plain,
            "after dead reckoning: {err_bias} m with bias states, {err_plain} m without"
        );
    }

    /// A gyro bias that does not hold still (the simulators' and the states' assumption
    /// is a constant): 0.2 °/s for the first 120 s, then −0.15 °/s. With a random walk
    /// the estimate follows; without one it stays between the two values and says it is
    /// certain.
    #[test]
    fn a_changing_gyro_bias_needs_the_random_walk() {
        let b = |k: usize| if k < 240 { 0.2f64 } else { -0.15 }.to_radians();
        let run = |walk: f64| {
            let p = MapParams {
                odometry_bias: Some(OdometryBias {
                    gyro_walk: walk,
                    ..OdometryBias::DEFAULT
                }),
                ..Default::default()
            };
            let (m, _) = ring_run(p, 0.025, &b, 600);
            let (x, P) = (m.vehicle(), m.P_vv());
            let (e, s) = (x[GYRO_STATE] - b(599), P[(GYRO_STATE, GYRO_STATE)].sqrt());
            eprintln!(
                "gyro walk {walk}: error {e:.6} ± {s:.6} rad/s (true {:.6})",
                b(599)
            );
            (e.abs(), s)
        };
        let (e, s) = run(OdometryBias::DEFAULT.gyro_walk);
        assert!(
            e < 3.0 * s && e < 0.15 * b(599).abs(),
            "default walk: {e} ± {s}"
        );
        let (e, s) = run(0.0);
        assert!(e > 10.0 * s && e > 0.5 * b(599).abs(), "no walk: {e} ± {s}");
    }

    #[test]
    fn velocity_update_and_odometry() {
        let mut m = map0();
        let v_body = Vector2::new(0.4, 0.1);
        m.update_dead_reckoning(&DeadReckoning {
            velocity: Some((v_body, Matrix2::identity() * 1e-4)),
            heading: None,
        })
        .unwrap();
        let v = m.vehicle();
        let (s, c) = v[2].sin_cos();
        let body = Vector2::new(c * v[3] + s * v[4], -s * v[3] + c * v[4]);
        assert!((body - v_body).norm() < 0.01);
        // odometry: hand-computed pose composition
        let mut m = map0();
        m.augment(&obs(3.0, 1.0)).unwrap();
        let odo = Odometry {
            dx: 1.0,
            dy: 0.5,
            dpsi: 0.1,
            Q: Matrix3::identity() * 1e-3,
        };
        let P0 = m.P.clone();
        m.predict_odometry(&odo).unwrap();
        let (s, c) = 0.3f64.sin_cos();
        let v = m.vehicle();
        assert!(close(v[0], 1.0 + c - 0.5 * s, 1e-12));
        assert!(close(v[1], 2.0 + s + 0.5 * c, 1e-12));
        assert!(close(v[2], 0.4, 1e-12));
        let mut J = DMatrix::identity(m.dim(), m.dim());
        J[(0, 2)] = -(s + 0.5 * c);
        J[(1, 2)] = c - 0.5 * s;
        let Ju = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        let mut want = &J * P0 * J.transpose();
        let add = Ju * Matrix3::identity() * 1e-3 * Ju.transpose();
        for a in 0..3 {
            for b in 0..3 {
                want[(a, b)] += add[(a, b)];
            }
        }
        assert!((&m.P - want).abs().max() < 1e-14);
        let mut bad = odo;
        bad.dx = f64::NAN;
        assert!(m.predict_odometry(&bad).is_err());
    }

    #[test]
    fn clone_from_copies_everything() {
        let mut a = map0();
        a.augment(&obs(3.0, 1.0)).unwrap();
        let mut b = map0();
        b.clone_from(&a); // different dimension: reallocates
        assert_eq!(
            (b.x.clone(), b.P.clone(), b.ids.clone()),
            (a.x.clone(), a.P.clone(), a.ids.clone())
        );
        a.predict(1.0).unwrap();
        a.update(0, &obs(3.1, 1.0)).unwrap();
        b.clone_from(&a); // same dimension: copies in place
        assert_eq!(b.x, a.x);
        assert_eq!(b.P, a.P);
        assert_eq!(b.target(0), a.target(0));
        assert_eq!(
            b.augment(&obs(1.0, 1.0)).unwrap(),
            a.clone().augment(&obs(1.0, 1.0)).unwrap()
        );
    }

    /// Loop-closure fusion: a landmark mapped twice (second time after odometry drift) is
    /// fused into the first; the duplicate is removed, the two estimates coincide before
    /// removal (constraint σ 1 mm), the vehicle moves by about the drift, and the dense and
    /// the local-submap filters agree. Bad input leaves the map unchanged.
    #[test]
    fn merge_targets_fuses_a_duplicate_and_corrects_the_vehicle() {
        let x0 = Vector6::zeros();
        let P0 = Matrix6::from_diagonal(&Vector6::new(1e-4, 1e-4, 1e-5, 1e-4, 1e-4, 1e-6));
        let dense = MapParams {
            full_pd_check_max_dim: 0,
            ..MapParams::default()
        };
        let local = MapParams {
            local_submap: Some(LocalSubmap {
                reach: 6.0,
                margin: 2.0,
            }),
            ..dense
        };
        let q = Matrix3::from_diagonal(&nalgebra::Vector3::new(5e-3, 5e-3, 1e-6));
        let mut out = Vec::new();
        for p in [dense, local] {
            let mut m = StochasticMap::new(p, x0, P0).unwrap();
            let a = m.augment(&obs(3.0, 1.0)).unwrap(); // landmark at (3, 1)
            let far = m.augment(&obs(2.0, -1.0)).unwrap();
            // drive 20 m out and back; the odometry over-reports the way out by 5 %
            for k in 0..40 {
                let dx = if k < 20 { 1.05 } else { -1.0 };
                let odo = Odometry {
                    dx,
                    dy: 0.0,
                    dpsi: 0.0,
                    Q: q,
                };
                m.predict_odometry(&odo).unwrap();
            }
            // truly back at the start: the landmark is seen at (3, 1) again, mapped anew
            let b = m.augment(&obs(3.0, 1.0)).unwrap();
            let before = m.vehicle();
            assert!(m.merge_targets(&[(a, a)], 1e-6).is_err());
            assert!(m.merge_targets(&[(a, 99)], 1e-6).is_err());
            assert!(m.merge_targets(&[(a, b)], 0.0).is_err());
            assert_eq!(m.n_targets(), 3, "unchanged on error");
            assert_eq!(m.vehicle(), before);
            m.merge_targets(&[(a, b)], 1e-6).unwrap();
            assert_eq!(m.ids(), &[a, far]);
            let v = m.vehicle();
            // the vehicle believed itself 1 m out (the duplicate 1 m off): the fusion
            // pulls it back to the first landmark's frame
            assert!((before[0] - 1.0).abs() < 1e-9, "drift {}", before[0]);
            assert!(v[0].abs() < 0.2, "vehicle x {}", v[0]);
            let t = m.target(a).unwrap();
            assert!(
                (t.x[0] - 3.0).abs() < 0.1 && (t.x[1] - 1.0).abs() < 0.1,
                "{t:?}"
            );
            m.check_positive_definite().unwrap();
            out.push((m.state().clone(), m.covariance().into_owned()));
        }
        assert!(
            (&out[0].0 - &out[1].0).amax() < 1e-9,
            "dense vs local state"
        );
        assert!(
            (&out[0].1 - &out[1].1).amax() < 1e-9,
            "dense vs local covariance"
        );
    }

    /// The local-submap EKF is the dense EKF up to rounding: a vehicle driving a 60 m line
    /// past 40 targets (folds as targets come into and leave reach), with odometry,
    /// constant-velocity steps, dead reckoning, stacked updates (also of a target outside
    /// the active set), augmentations and a removal.
    #[test]
    fn local_submap_matches_the_dense_filter() {
        let x0 = Vector6::new(0.0, 0.0, 0.05, 0.0, 0.0, 0.0);
        let P0 = Matrix6::from_diagonal(&Vector6::new(1e-4, 1e-4, 1e-5, 1e-4, 1e-4, 1e-6));
        let pl = MapParams {
            local_submap: Some(LocalSubmap {
                reach: 6.0,
                margin: 2.0,
            }),
            full_pd_check_max_dim: 0,
            ..MapParams::default()
        };
        let pd = MapParams {
            full_pd_check_max_dim: 0,
            ..MapParams::default()
        };
        let mut d = StochasticMap::new(pd, x0, P0).unwrap();
        let mut l = StochasticMap::new(pl, x0, P0).unwrap();
        let q = Matrix3::from_diagonal(&nalgebra::Vector3::new(4e-4, 1e-4, 2e-5));
        let mut folds = 0;
        let mut max_b = 0;
        let mut removed = false;
        for k in 0..120 {
            let odo = Odometry {
                dx: 0.5,
                dy: 0.01 * (k as f64 * 0.7).sin(),
                dpsi: 0.004 * (k as f64 * 0.3).cos(),
                Q: q,
            };
            let b_before = l.local.as_ref().unwrap().b.clone();
            if k % 7 == 3 {
                d.predict(0.1).unwrap();
                l.predict(0.1).unwrap();
            } else {
                d.predict_odometry(&odo).unwrap();
                l.predict_odometry(&odo).unwrap();
            }
            if l.local.as_ref().unwrap().b != b_before {
                folds += 1;
            }
            max_b = max_b.max(l.local.as_ref().unwrap().b.len());
            if k % 3 == 0 {
                let z = obs(
                    1.5 + (k % 5) as f64 * 0.4,
                    if k % 2 == 0 { 1.0 } else { -1.2 },
                );
                d.augment(&z).unwrap();
                l.augment(&z).unwrap();
            }
            if k % 10 == 5 {
                let dr = DeadReckoning {
                    velocity: Some((Vector2::new(0.4, 0.0), Matrix2::identity() * 0.01)),
                    heading: Some((d.vehicle()[2] + 0.001, 1e-4)),
                };
                d.update_dead_reckoning(&dr).unwrap();
                l.update_dead_reckoning(&dr).unwrap();
            }
            // update the targets within 4 m (predicted), plus every 25 steps the first
            // target (far behind: outside the active set)
            let mut batch = Vec::new();
            for t in 0..d.n_targets() {
                let h = d.predict_xy(t);
                if h.norm() < 4.0 {
                    let zz = obs(h[0] + 0.02, h[1] - 0.01);
                    batch.push((d.ids()[t], zz));
                }
            }
            if k % 25 == 24 && k >= 49 && !batch.iter().any(|b| b.0 == d.ids()[0]) {
                assert!(!l.is_active(0), "target 0 far behind");
                let h = d.predict_xy(0);
                batch.push((d.ids()[0], obs(h[0] - 0.05, h[1] + 0.03)));
            }
            if !batch.is_empty() {
                let a = d.update_batch(&batch).unwrap();
                let b = l.update_batch(&batch).unwrap();
                for (ia, ib) in a.iter().zip(&b) {
                    assert!((ia.nu_xy - ib.nu_xy).amax() < 1e-9);
                    assert!((ia.S_xy - ib.S_xy).amax() < 1e-9);
                }
            }
            if k == 80 && !removed {
                let id = d.ids()[3];
                d.remove(id).unwrap();
                l.remove(id).unwrap();
                removed = true;
            }
            // every query agrees
            assert_eq!(d.dim(), l.dim());
            let dx = (d.state() - l.state()).amax();
            assert!(dx < 1e-9, "step {k}: state differs by {dx}");
            assert!((d.P_vv() - l.P_vv()).amax() < 1e-12, "step {k}");
            for t in 0..d.n_targets() {
                let (a, b) = (d.target_at(t), l.target_at(t));
                assert!((a.P - b.P).amax() < 1e-12, "step {k} target {t}");
                assert!((d.P_pose_target(t) - l.P_pose_target(t)).amax() < 1e-12);
                let (_, sa) = d.predict_obs(t);
                let (_, sb) = l.predict_obs(t);
                assert!((sa - sb).amax() < 1e-12);
            }
        }
        let dP = (&*d.covariance() - &*l.covariance()).amax();
        assert!(dP < 1e-12, "covariance differs by {dP}");
        l.check_positive_definite().unwrap();
        assert!(folds >= 5, "{folds} folds");
        assert!(max_b >= 20, "B held up to {max_b} states");
        assert!(l.active_targets() < l.n_targets());
        // a clone (snapshot) continues identically
        let mut l2 = StochasticMap::new(pl, x0, P0).unwrap();
        l2.clone_from(&l);
        assert_eq!(l2.state(), l.state());
        assert_eq!(*l2.covariance(), *l.covariance());
        // bad settings are refused
        let bad = MapParams {
            local_submap: Some(LocalSubmap {
                reach: f64::NAN,
                margin: 1.0,
            }),
            ..MapParams::default()
        };
        assert!(StochasticMap::new(bad, x0, P0).is_err());
    }

    #[test]
    fn remove_deletes_rows_and_columns() {
        let mut m = map0();
        let a = m.augment(&obs(3.0, 1.0)).unwrap();
        let b = m.augment(&obs(2.0, -1.0)).unwrap();
        let c = m.augment(&obs(4.0, 0.0)).unwrap();
        let tc = m.target(c).unwrap();
        let Pac = m.P[(6, 10)];
        m.remove(b).unwrap();
        assert_eq!(m.dim(), 10);
        assert_eq!(m.ids(), &[a, c]);
        assert_eq!(m.target(c).unwrap(), tc);
        assert_eq!(m.P[(6, 8)], Pac);
        assert!(m.remove(b).is_err());
        let d = m.augment(&obs(1.0, 1.0)).unwrap();
        assert_eq!(d, 3, "ids are never reused");
    }
}
