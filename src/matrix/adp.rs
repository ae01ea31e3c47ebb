//! ADP: achievable dynamic performance.
//!
//! [`AdpLimits`] is the measure passed up to ADM/APP/ATG: what the vehicle can still do.
//! `LimitDetector` is the on-line estimate (the paper's "limit detection system" that
//! identified the rudder position limits of the GT-Max): it watches one channel's
//! commanded and achieved values, and when the achieved value stays below the command
//! (saturation) for `window` consecutive samples it estimates the new limit as the largest
//! achieved magnitude in that run, times a safety factor.

use super::MatrixError;

/// The vehicle's current dynamic limits (SI units).
///
/// * `v_max`, `v_min`: horizontal speed bounds (m/s); `v_min = 0` for a rotorcraft.
/// * `a_max`: bound on the magnitude of the 3-D acceleration (m/s², gravity excluded).
/// * `turn_rate_max`: bound on |dψ/dt| (rad/s). The minimum turn radius at speed v is
///   `v / turn_rate_max`.
/// * `climb_rate_max`: bound on |dz/dt| (m/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdpLimits {
    /// Largest horizontal speed (m/s, > 0).
    pub v_max: f64,
    /// Smallest horizontal speed (m/s, ≥ 0; 0 for a rotorcraft).
    pub v_min: f64,
    /// Largest 3-D acceleration magnitude (m/s², gravity excluded).
    pub a_max: f64,
    /// Largest |dψ/dt| (rad/s).
    pub turn_rate_max: f64,
    /// Largest |dz/dt| (m/s).
    pub climb_rate_max: f64,
}

impl Default for AdpLimits {
    /// A small helicopter in the GT-Max class, scaled to the simulator.
    fn default() -> Self {
        Self {
            v_max: 10.0,
            v_min: 0.0,
            a_max: 3.0,
            turn_rate_max: 0.5,
            climb_rate_max: 2.0,
        }
    }
}

impl AdpLimits {
    /// Errors on NaN, infinite, zero or negative limits, and on `v_min ≥ v_max`.
    pub fn validate(&self) -> Result<(), MatrixError> {
        let pos = |field: &'static str, value: f64| {
            if !value.is_finite() {
                Err(MatrixError::InvalidLimit {
                    field,
                    value,
                    reason: "not finite",
                })
            } else if value <= 0.0 {
                Err(MatrixError::InvalidLimit {
                    field,
                    value,
                    reason: "must be > 0",
                })
            } else {
                Ok(())
            }
        };
        pos("v_max", self.v_max)?;
        pos("a_max", self.a_max)?;
        pos("turn_rate_max", self.turn_rate_max)?;
        pos("climb_rate_max", self.climb_rate_max)?;
        if !self.v_min.is_finite() || self.v_min < 0.0 || self.v_min >= self.v_max {
            return Err(MatrixError::InvalidLimit {
                field: "v_min",
                value: self.v_min,
                reason: "must be finite and in [0, v_max)",
            });
        }
        Ok(())
    }

    /// Minimum turn radius at horizontal speed `v`.
    pub fn min_turn_radius(&self, v: f64) -> f64 {
        v / self.turn_rate_max
    }
}

/// Which limit a detector watches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Channel {
    /// The turn rate (rad/s).
    TurnRate,
    /// The climb rate (m/s).
    ClimbRate,
}

impl Channel {
    /// The [`AdpLimits`] field it bounds ("turn_rate_max" or "climb_rate_max").
    pub fn field(self) -> &'static str {
        match self {
            Channel::TurnRate => "turn_rate_max",
            Channel::ClimbRate => "climb_rate_max",
        }
    }
}

/// A lowered limit reported by the detector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct AdpUpdate {
    /// The channel whose limit was lowered.
    pub channel: Channel,
    /// The limit before (channel units).
    pub old: f64,
    /// The lowered limit (channel units).
    pub new: f64,
}

/// On-line saturation detector for one channel.
#[derive(Clone, Debug)]
pub(crate) struct LimitDetector {
    /// The channel watched.
    pub channel: Channel,
    /// Consecutive saturated samples needed.
    pub window: usize,
    /// |command| − |achieved| above this counts as saturated (channel units).
    pub tol: f64,
    /// New limit = largest achieved magnitude in the run × `safety`.
    pub safety: f64,
    run: usize,
    run_max: f64,
}

impl LimitDetector {
    /// A detector for `channel`: 6 samples, tolerance 0.02, safety factor 0.9.
    pub fn new(channel: Channel) -> Self {
        Self {
            channel,
            window: 6,
            tol: 0.02,
            safety: 0.9,
            run: 0,
            run_max: 0.0,
        }
    }

    /// Feeds one (commanded, achieved) sample. Returns the lowered limit when a
    /// saturation run completes and its estimate is clearly below `current`.
    pub fn observe(&mut self, cmd: f64, achieved: f64, current: f64) -> Option<AdpUpdate> {
        if !(cmd.is_finite() && achieved.is_finite()) {
            self.run = 0;
            return None;
        }
        let saturated = cmd.abs() > achieved.abs() + self.tol && cmd * achieved >= 0.0;
        if !saturated {
            self.run = 0;
            self.run_max = 0.0;
            return None;
        }
        self.run += 1;
        self.run_max = self.run_max.max(achieved.abs());
        if self.run < self.window {
            return None;
        }
        self.run = 0;
        let est = self.run_max * self.safety;
        self.run_max = 0.0;
        if est > 0.0 && est < 0.95 * current {
            Some(AdpUpdate {
                channel: self.channel,
                old: current,
                new: est,
            })
        } else {
            None
        }
    }
}

/// The ADP layer: current limits plus one detector per monitored channel.
#[derive(Clone, Debug)]
pub(crate) struct Adp {
    limits: AdpLimits,
    detectors: Vec<LimitDetector>,
}

impl Adp {
    /// ADP starting from `limits` (validated), with a detector on the turn and the climb rate.
    pub fn new(limits: AdpLimits) -> Result<Self, MatrixError> {
        limits.validate()?;
        Ok(Self {
            limits,
            detectors: vec![
                LimitDetector::new(Channel::TurnRate),
                LimitDetector::new(Channel::ClimbRate),
            ],
        })
    }

    /// The limits as currently believed.
    pub fn limits(&self) -> &AdpLimits {
        &self.limits
    }

    /// Feeds the inner loop's commanded and achieved turn and climb rates; applies and
    /// returns any lowered limit.
    pub fn observe(&mut self, cmd: [f64; 2], achieved: [f64; 2]) -> Vec<AdpUpdate> {
        let mut out = Vec::new();
        for (k, det) in self.detectors.iter_mut().enumerate() {
            let cur = match det.channel {
                Channel::TurnRate => self.limits.turn_rate_max,
                Channel::ClimbRate => self.limits.climb_rate_max,
            };
            if let Some(u) = det.observe(cmd[k], achieved[k], cur) {
                match u.channel {
                    Channel::TurnRate => self.limits.turn_rate_max = u.new,
                    Channel::ClimbRate => self.limits.climb_rate_max = u.new,
                }
                out.push(u);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field() {
        let mut l = AdpLimits::default();
        assert!(l.validate().is_ok());
        l.turn_rate_max = 0.0;
        let e = l.validate().unwrap_err().to_string();
        assert!(e.contains("turn_rate_max") && e.contains("> 0"), "{e}");
        l.turn_rate_max = f64::NAN;
        assert!(l.validate().unwrap_err().to_string().contains("not finite"));
        let l = AdpLimits {
            v_min: 12.0,
            ..Default::default()
        };
        assert!(l.validate().unwrap_err().to_string().contains("v_min"));
        assert!(Adp::new(AdpLimits {
            a_max: -1.0,
            ..Default::default()
        })
        .is_err());
    }

    #[test]
    fn detects_a_locked_rudder() {
        let mut adp = Adp::new(AdpLimits::default()).unwrap();
        // unsaturated tracking: no update
        for _ in 0..50 {
            assert!(adp.observe([0.3, 0.0], [0.3, 0.0]).is_empty());
        }
        // saturated at 0.15 rad/s while 0.3 is commanded
        let mut got = None;
        for k in 0..20 {
            let u = adp.observe([0.3, 0.0], [0.15, 0.0]);
            if !u.is_empty() {
                got = Some((k, u[0]));
                break;
            }
        }
        let (k, u) = got.expect("saturation detected");
        assert_eq!(k + 1, 6);
        assert_eq!(u.channel, Channel::TurnRate);
        assert!((u.new - 0.135).abs() < 1e-12 && u.old == 0.5);
        assert_eq!(adp.limits().turn_rate_max, u.new);
        // the command is clamped by the new limit from now on: no further update
        for _ in 0..20 {
            assert!(adp.observe([0.135, 0.0], [0.135, 0.0]).is_empty());
        }
    }
}
