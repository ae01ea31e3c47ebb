//! The stochastic map: an augmented-state EKF holding the vehicle and every static target
//! (Smith–Self–Cheeseman; SPEC Part 1.4, paper eqs. 1–10 and 15–23).
//!
//! * [`StochasticMap`] — state `x = [x_v, x_1, …, x_N]`, covariance `P`; `predict`,
//!   `predict_odometry`, `innovation`, `update`/`update_batch` (Joseph form, symmetric by
//!   construction), dead-reckoning updates, `augment` (both Jacobians `G_v`, `G_z`),
//!   `remove` and a Cholesky positive-definiteness check.
//! * [`Observation`] — one sonar return in the vehicle frame (x forward, y left, metres)
//!   with optional size (m²) and first invariant moment φ1, optional covariance `R`.
//! * [`ObservationFrame`] — all returns of one sonar frame plus its time, the sensor's field
//!   of view and optional odometry / dead-reckoning inputs.
//!
//! Errors are [`SlamError`] values: non-finite input never enters the filter state, and a
//! covariance that stops being positive definite is reported, not propagated as NaN.
#![allow(non_snake_case)]

pub mod ekf;
pub mod health;

pub use ekf::{
    wrap_angle, DeadReckoning, Innovation, MapParams, MeasurementNoise, Odometry, StochasticMap,
    TargetEstimate, TargetId, TARGET_DIM, TARGET_JOINT_DIM, VEHICLE_DIM,
};

use nalgebra::Matrix4;

/// Errors of the stochastic map.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SlamError {
    /// A non-finite number (NaN or ±∞) was offered to the filter; nothing was changed.
    #[error("non-finite value in {field}")]
    NonFinite {
        /// Name of the offending input.
        field: String,
    },
    /// A covariance (P, S or R) is not positive definite after / before a step.
    #[error("covariance not positive definite ({stage})")]
    NotPositiveDefinite {
        /// Which step and matrix failed.
        stage: String,
    },
    /// The target id is not (or no longer) in the map.
    #[error("unknown target id {0}")]
    UnknownTarget(TargetId),
    /// A parameter is out of range (name, value).
    #[error("invalid parameter {name} = {value}")]
    InvalidParameter {
        /// Name of the parameter.
        name: String,
        /// The rejected value.
        value: f64,
    },
}

/// One return in the vehicle frame: x forward, y to the left (metres).
///
/// `size` is the blob area (m²) and `phi1` the first Hu invariant moment, both optional.
/// `R` is the 4×4 covariance over `(x, y, size, phi1)`; rows/columns of absent components
/// are ignored, and so are the cross terms between position and the features (the features
/// are filtered as independent measurements, see [`StochasticMap`]). When `R` is `None` the
/// map's [`MeasurementNoise`] gives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Forward position (m, vehicle frame).
    pub x: f64,
    /// Leftward position (m, vehicle frame).
    pub y: f64,
    /// Blob area (m²), if measured.
    pub size: Option<f64>,
    /// First Hu invariant moment (dimensionless), if measured.
    pub phi1: Option<f64>,
    /// Covariance over `(x, y, size, phi1)`; `None`: the map's [`MeasurementNoise`].
    pub R: Option<Matrix4<f64>>,
}

impl Observation {
    /// A position-only observation with the default noise.
    pub fn xy(x: f64, y: f64) -> Self {
        Observation {
            x,
            y,
            size: None,
            phi1: None,
            R: None,
        }
    }

    /// Builder: add the size (m²) and first invariant moment.
    pub fn with_features(mut self, size: Option<f64>, phi1: Option<f64>) -> Self {
        self.size = size;
        self.phi1 = phi1;
        self
    }

    /// Builder: explicit 4×4 covariance over (x, y, size, phi1).
    pub fn with_R(mut self, R: Matrix4<f64>) -> Self {
        self.R = Some(R);
        self
    }

    /// Which features are present: `[size, phi1]`.
    pub fn feature_mask(&self) -> [bool; 2] {
        [self.size.is_some(), self.phi1.is_some()]
    }

    /// Measurement dimension (2, 3 or 4).
    pub fn dim(&self) -> usize {
        2 + self.size.is_some() as usize + self.phi1.is_some() as usize
    }

    /// Reject NaN/∞ anywhere, naming the field (`what` says which observation).
    pub fn validate(&self, what: &str) -> Result<(), SlamError> {
        let bad = |f: &str| SlamError::NonFinite {
            field: format!("{what}.{f}"),
        };
        if !self.x.is_finite() {
            return Err(bad("x"));
        }
        if !self.y.is_finite() {
            return Err(bad("y"));
        }
        if matches!(self.size, Some(v) if !v.is_finite()) {
            return Err(bad("size"));
        }
        if matches!(self.phi1, Some(v) if !v.is_finite()) {
            return Err(bad("phi1"));
        }
        if let Some(R) = &self.R {
            if R.iter().any(|v| !v.is_finite()) {
                return Err(bad("R"));
            }
        }
        Ok(())
    }
}

/// The sensor's field of view in the vehicle frame, used to decide which targets were
/// expected to be detected (the `(1 − P_D)` miss terms and deletion counts).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FieldOfView {
    /// Minimum and maximum range (m).
    pub range_min: f64,
    /// Maximum range (m).
    pub range_max: f64,
    /// Bearing of the sector centre (rad, 0 = straight ahead, positive to the left).
    pub bearing_centre: f64,
    /// Half the sector width (rad).
    pub half_span: f64,
}

impl FieldOfView {
    /// A sector of `span` radians centred ahead, from `range_min` to `range_max`.
    pub fn sector(range_min: f64, range_max: f64, span: f64) -> Self {
        FieldOfView {
            range_min,
            range_max,
            bearing_centre: 0.0,
            half_span: 0.5 * span,
        }
    }

    /// Is the vehicle-frame point (x, y) inside the sector?
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let r = x.hypot(y);
        if r < self.range_min || r > self.range_max {
            return false;
        }
        wrap_angle(y.atan2(x) - self.bearing_centre).abs() <= self.half_span
    }

    /// Probability that a point distributed as N(`z`, `A`) (vehicle frame, m; `A` its 2×2
    /// covariance) lies inside the sector. Range and bearing are treated as independent
    /// Gaussians from the linearisation at `z`: `σ_r² = u_rᵀ A u_r`, `σ_θ² = u_tᵀ A u_t / r²`
    /// (`u_r`, `u_t` the radial and tangential unit vectors), so the result is
    /// `[Φ((r_max − r)/σ_r) − Φ((r_min − r)/σ_r)] · [Φ((α − θ)/σ_θ) − Φ((−α − θ)/σ_θ)]`
    /// with `α` the half span (the bearing factor is 1 for a full circle). With a zero
    /// variance a factor is the indicator of [`contains`](Self::contains)'s test.
    pub fn probability_inside(
        &self,
        z: &nalgebra::Vector2<f64>,
        A: &nalgebra::Matrix2<f64>,
    ) -> f64 {
        let r = z.norm();
        if r < 1e-9 {
            return if self.range_min <= 0.0 { 1.0 } else { 0.0 };
        }
        let ur = z / r;
        let ut = nalgebra::Vector2::new(-ur[1], ur[0]);
        let sr = (ur.dot(&(A * ur))).max(0.0).sqrt();
        let sb = (ut.dot(&(A * ut))).max(0.0).sqrt() / r;
        // P(lo ≤ X ≤ hi) for X ~ N(m, s²)
        let band = |lo: f64, hi: f64, m: f64, s: f64| -> f64 {
            if s <= 0.0 || !s.is_finite() {
                return if m >= lo && m <= hi { 1.0 } else { 0.0 };
            }
            let cdf = |x: f64| {
                0.5 * statrs::function::erf::erfc(-(x - m) / (s * std::f64::consts::SQRT_2))
            };
            (cdf(hi) - cdf(lo)).clamp(0.0, 1.0)
        };
        let p_r = band(self.range_min, self.range_max, r, sr);
        let p_b = if self.half_span >= std::f64::consts::PI {
            1.0
        } else {
            let th = wrap_angle(z[1].atan2(z[0]) - self.bearing_centre);
            band(-self.half_span, self.half_span, th, sb)
        };
        p_r * p_b
    }

    /// Area of the sector (m²): the surveillance volume `V` for position-only densities.
    pub fn area(&self) -> f64 {
        self.half_span * (self.range_max.powi(2) - self.range_min.powi(2))
    }
}

/// All returns of one sonar frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ObservationFrame {
    /// Frame time (s). Must not decrease from frame to frame; gaps are allowed (the
    /// prediction simply covers the longer interval).
    pub t: f64,
    /// The returns of the frame, in no particular order.
    pub observations: Vec<Observation>,
    /// Field of view of this frame; `None` falls back to the associator's default, and if
    /// that is `None` too every target counts as in view.
    pub fov: Option<FieldOfView>,
    /// Odometry since the previous frame; when present it replaces the constant-velocity
    /// prediction.
    pub odometry: Option<Odometry>,
    /// Dead-reckoning measurements at this frame, applied as extra EKF updates.
    pub dead_reckoning: Option<DeadReckoning>,
}

impl ObservationFrame {
    /// A frame with only observations.
    pub fn new(t: f64, observations: Vec<Observation>) -> Self {
        ObservationFrame {
            t,
            observations,
            ..Default::default()
        }
    }

    /// Validate every number (time, observations, odometry, dead reckoning).
    pub fn validate(&self) -> Result<(), SlamError> {
        if !self.t.is_finite() {
            return Err(SlamError::NonFinite {
                field: "frame.t".into(),
            });
        }
        for (j, o) in self.observations.iter().enumerate() {
            o.validate(&format!("observation[{j}]"))?;
        }
        if let Some(o) = &self.odometry {
            o.validate()?;
        }
        if let Some(d) = &self.dead_reckoning {
            d.validate()?;
        }
        Ok(())
    }
}
