//! Odometry algebra for landmark logs: composing relative motions `a ⊕ b` with their 3×3
//! covariances (first order), splitting one motion at an intermediate time (constant twist
//! over the interval), and range–bearing ↔ x–y covariance conversion.
//!
//! A relative motion `(dx, dy, dψ)` is expressed in the vehicle frame at its start (x
//! forward, y left). Composition `c = a ⊕ b`:
//! `c = (a_x + cos a_ψ b_x − sin a_ψ b_y, a_y + sin a_ψ b_x + cos a_ψ b_y, a_ψ + b_ψ)` and
//! `Q_c = J_a Q_a J_aᵀ + J_b Q_b J_bᵀ` with `J_a = ∂c/∂a`, `J_b = ∂c/∂b`. This is the same
//! linearisation as applying `a` then `b` to the EKF one after the other
//! ([`StochasticMap::predict_odometry`](crate::slam::StochasticMap::predict_odometry)), so
//! composing the odometry rows between two sightings and predicting once gives the same
//! pose covariance as predicting at every odometry step (tested).
#![allow(non_snake_case)]

use crate::slam::{wrap_angle, Odometry};
use nalgebra::{Matrix2, Matrix3};

/// The identity motion with zero covariance.
pub fn identity() -> Odometry {
    Odometry {
        dx: 0.0,
        dy: 0.0,
        dpsi: 0.0,
        Q: Matrix3::zeros(),
    }
}

/// `a ⊕ b` (first `a`, then `b` in the frame reached by `a`) and its covariance.
pub fn compose(a: &Odometry, b: &Odometry) -> Odometry {
    let (s, c) = a.dpsi.sin_cos();
    let dx = a.dx + c * b.dx - s * b.dy;
    let dy = a.dy + s * b.dx + c * b.dy;
    let Ja = Matrix3::new(
        1.0,
        0.0,
        -s * b.dx - c * b.dy,
        0.0,
        1.0,
        c * b.dx - s * b.dy,
        0.0,
        0.0,
        1.0,
    );
    let Jb = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
    let Q = Ja * a.Q * Ja.transpose() + Jb * b.Q * Jb.transpose();
    Odometry {
        dx,
        dy,
        dpsi: wrap_angle(a.dpsi + b.dpsi),
        Q: 0.5 * (Q + Q.transpose()),
    }
}

/// `V(ω)` of the SE(2) exponential: translation = `V(ω) · v` for a constant twist `(v, ω)`
/// applied over unit time.
fn v_matrix(w: f64) -> Matrix2<f64> {
    let (a, b) = if w.abs() < 1e-9 {
        (1.0 - w * w / 6.0, 0.5 * w)
    } else {
        (w.sin() / w, (1.0 - w.cos()) / w)
    };
    Matrix2::new(a, -b, b, a)
}

/// Splits motion `m` at fraction `alpha ∈ [0, 1]` of its interval, assuming a constant
/// twist over the interval (constant forward/lateral speed and turn rate): returns
/// `(first, rest)` with `first ⊕ rest = m` exactly in the mean; the covariance is shared
/// in proportion (`α Q`, `(1 − α) Q`, a random-walk model of odometry noise).
pub fn split(m: &Odometry, alpha: f64) -> (Odometry, Odometry) {
    let alpha = alpha.clamp(0.0, 1.0);
    let w = m.dpsi;
    let v = v_matrix(w)
        .try_inverse()
        .map(|Vi| Vi * nalgebra::Vector2::new(m.dx, m.dy))
        .unwrap_or(nalgebra::Vector2::new(m.dx, m.dy));
    let part = |f: f64| {
        let t = v_matrix(w * f) * (v * f);
        Odometry {
            dx: t[0],
            dy: t[1],
            dpsi: w * f,
            Q: m.Q * f,
        }
    };
    (part(alpha), part(1.0 - alpha))
}

/// Range–bearing point `(r, θ)` (θ positive to the left of forward) in x–y, and the x–y
/// covariance of a range–bearing covariance `[[r_rr, r_rb], [r_rb, r_bb]]` at that point
/// (`J D Jᵀ`, `J = ∂(x, y)/∂(r, θ)`).
pub fn polar_to_xy(r: f64, theta: f64, D: &Matrix2<f64>) -> (f64, f64, Matrix2<f64>) {
    let (s, c) = theta.sin_cos();
    let J = Matrix2::new(c, -r * s, s, r * c);
    let R = J * D * J.transpose();
    (r * c, r * s, 0.5 * (R + R.transpose()))
}

/// The range–bearing covariance of an x–y covariance at point `(x, y)` (inverse of
/// [`polar_to_xy`]'s mapping; `None` at the origin).
pub fn xy_cov_to_polar(x: f64, y: f64, R: &Matrix2<f64>) -> Option<Matrix2<f64>> {
    let r = x.hypot(y);
    if r < 1e-12 {
        return None;
    }
    let th = y.atan2(x);
    let (s, c) = th.sin_cos();
    let J = Matrix2::new(c, -r * s, s, r * c);
    let Ji = J.try_inverse()?;
    Some(Ji * R * Ji.transpose())
}

/// Screening of the odometry's turn against the vehicle's yaw dynamics (issue 10): a
/// gyro glitch or a wheel slip can turn one odometry step by tens of degrees while its
/// covariance says a fraction of one; the map is then seen rotated and re-mapped. A
/// frame's turn `dψ_k` over `Δt_k` is compared with the turn the previous frame's rate
/// predicts, `r_{k−1} Δt_k`: a difference beyond
/// `k_sigma · √(Q_ψψ,k + (Δt_k/Δt_{k−1})² Q_ψψ,k−1) + max_yaw_accel · Δt_k²` is a turn no
/// vehicle with that yaw acceleration makes. The frame's turn is then replaced by the
/// predicted one and its variance raised by `(max_yaw_accel · Δt_k²)²` (what the rate can
/// have changed by): the odometry's rotation is treated as a failed measurement and the
/// landmarks correct the rest. The translation is kept.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct OdometryScreen {
    /// Largest plausible yaw acceleration (rad/s²).
    pub max_yaw_accel: f64,
    /// Allowance in odometry σ on top of it.
    pub k_sigma: f64,
}

impl Default for OdometryScreen {
    /// 6 rad/s² (a turn-rate change of 0.6 rad/s within 0.1 s: sharper than a car's
    /// steering; the landmark simulator's pure-pursuit steering reaches 5 rad/s² at a
    /// waypoint switch) and 5 σ.
    fn default() -> Self {
        OdometryScreen {
            max_yaw_accel: 6.0,
            k_sigma: 5.0,
        }
    }
}

impl OdometryScreen {
    /// Checks the settings; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("max_yaw_accel", self.max_yaw_accel),
            ("k_sigma", self.k_sigma),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("odometry_screen.{name} = {v} (expected > 0)"));
            }
        }
        Ok(())
    }

    /// Screens the odometry of `frames` in place (frames without odometry, or after one
    /// without, are not judged); returns the indices of the frames whose turn was replaced.
    pub fn apply(&self, frames: &mut [crate::slam::ObservationFrame]) -> Vec<usize> {
        let mut flagged = Vec::new();
        // (rate, variance of the previous frame's turn, its Δt)
        let mut prev: Option<(f64, f64, f64)> = None;
        let mut t_prev: Option<f64> = None;
        for (k, f) in frames.iter_mut().enumerate() {
            let dt = t_prev.map(|t| f.t - t);
            t_prev = Some(f.t);
            let (Some(dt), Some(o)) = (dt.filter(|d| *d > 0.0), f.odometry.as_mut()) else {
                prev = None;
                continue;
            };
            let q = o.Q[(2, 2)].max(0.0);
            if let Some((r, q_prev, dt_prev)) = prev {
                let pred = r * dt;
                let room = self.max_yaw_accel * dt * dt;
                let bound = self.k_sigma * (q + (dt / dt_prev).powi(2) * q_prev).sqrt() + room;
                if wrap_angle(o.dpsi - pred).abs() > bound {
                    o.dpsi = pred;
                    o.Q[(2, 2)] = q + room * room;
                    flagged.push(k);
                }
            }
            prev = Some((o.dpsi / dt, o.Q[(2, 2)], dt));
        }
        flagged
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::slam::{MapParams, StochasticMap};
    use nalgebra::{Matrix6, Vector6};

    fn odo(dx: f64, dy: f64, dpsi: f64, q: [f64; 6]) -> Odometry {
        // q = [xx, xy, xpsi, yy, ypsi, psipsi]
        Odometry {
            dx,
            dy,
            dpsi,
            Q: Matrix3::new(q[0], q[1], q[2], q[1], q[3], q[4], q[2], q[4], q[5]),
        }
    }

    #[test]
    fn composed_prediction_equals_stepwise_prediction() {
        let steps = [
            odo(0.3, 0.01, 0.05, [1e-3, 1e-5, 2e-5, 4e-4, 1e-5, 1e-4]),
            odo(0.25, -0.02, -0.1, [2e-3, 0.0, 0.0, 1e-4, 0.0, 3e-4]),
            odo(0.4, 0.0, 0.2, [1e-3, 2e-4, -1e-5, 5e-4, 3e-5, 2e-4]),
        ];
        let x0 = Vector6::new(1.0, -2.0, 0.7, 0.0, 0.0, 0.0);
        let P0 = Matrix6::from_diagonal(&Vector6::new(0.01, 0.02, 0.003, 0.1, 0.1, 0.01));
        let mut m1 = StochasticMap::new(MapParams::default(), x0, P0).unwrap();
        m1.augment(&crate::slam::Observation::xy(3.0, 1.0)).unwrap();
        let mut m2 = m1.clone();
        for s in &steps {
            m1.predict_odometry(s).unwrap();
        }
        let mut c = identity();
        for s in &steps {
            c = compose(&c, s);
        }
        m2.predict_odometry(&c).unwrap();
        let d = (m1.state() - m2.state()).amax();
        assert!(d < 1e-12, "state differs by {d}");
        let d = (&*m1.covariance() - &*m2.covariance()).amax();
        assert!(d < 1e-12, "covariance differs by {d}");
    }

    #[test]
    fn split_recomposes_to_the_original() {
        for (m, a) in [
            (odo(1.0, 0.1, 0.3, [1e-3, 0.0, 0.0, 1e-3, 0.0, 1e-4]), 0.3),
            (
                odo(0.5, -0.05, -1.2, [1e-3, 0.0, 0.0, 1e-3, 0.0, 1e-4]),
                0.8,
            ),
            (odo(0.5, 0.0, 0.0, [1e-3, 0.0, 0.0, 1e-3, 0.0, 1e-4]), 0.5),
        ] {
            let (p, q) = split(&m, a);
            let c = compose(&p, &q);
            assert!((c.dx - m.dx).abs() < 1e-12 && (c.dy - m.dy).abs() < 1e-12);
            assert!((c.dpsi - m.dpsi).abs() < 1e-12);
            assert!((p.dpsi - a * m.dpsi).abs() < 1e-12);
            assert!((p.Q[(0, 0)] - a * m.Q[(0, 0)]).abs() < 1e-15);
        }
    }

    #[test]
    fn composed_covariance_matches_monte_carlo() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let n = Normal::new(0.0, 1.0).unwrap();
        let (sd, sy, sp) = (0.01, 0.004, 0.01);
        let step = odo(0.2, 0.0, 0.02, [sd * sd, 0.0, 0.0, sy * sy, 0.0, sp * sp]);
        let k = 40;
        let mut c = identity();
        for _ in 0..k {
            c = compose(&c, &step);
        }
        let runs = 4000;
        let mut acc = Matrix3::zeros();
        for _ in 0..runs {
            let mut m = identity();
            for _ in 0..k {
                let s = odo(
                    0.2 + sd * n.sample(&mut rng),
                    sy * n.sample(&mut rng),
                    0.02 + sp * n.sample(&mut rng),
                    [0.0; 6],
                );
                m = compose(&m, &s);
            }
            let e = nalgebra::Vector3::new(m.dx - c.dx, m.dy - c.dy, wrap_angle(m.dpsi - c.dpsi));
            acc += e * e.transpose();
        }
        let emp = acc / runs as f64;
        for i in 0..3 {
            let r = emp[(i, i)] / c.Q[(i, i)];
            assert!((0.85..1.15).contains(&r), "var {i}: MC/linear = {r}");
        }
    }

    #[test]
    fn polar_covariance_round_trip() {
        let D = Matrix2::new(0.01, 1e-4, 1e-4, 3e-4);
        let (x, y, R) = polar_to_xy(12.0, 0.6, &D);
        assert!((x.hypot(y) - 12.0).abs() < 1e-12);
        let back = xy_cov_to_polar(x, y, &R).unwrap();
        assert!((back - D).amax() < 1e-12);
    }

    #[test]
    fn odometry_screen_replaces_only_an_implausible_turn() {
        use crate::slam::ObservationFrame;
        let step = |dpsi: f64| Odometry {
            dx: 0.2,
            dy: 0.0,
            dpsi,
            Q: Matrix3::from_diagonal(&nalgebra::Vector3::new(1e-4, 1e-4, 1e-6)),
        };
        // a turn that builds up at 5 rad/s² (0.05 rad more per 0.1 s step: allowed), then
        // one step with a 0.33 rad glitch
        let turns = [0.0, 0.05, 0.10, 0.10, 0.10 + 0.33, 0.10, 0.05];
        let log = || -> Vec<ObservationFrame> {
            turns
                .iter()
                .enumerate()
                .map(|(k, &w)| {
                    let mut f = ObservationFrame::new(0.1 * k as f64, Vec::new());
                    f.odometry = Some(step(w));
                    f
                })
                .collect()
        };
        let mut frames = log();
        let s = OdometryScreen::default();
        assert_eq!(s.apply(&mut frames), vec![4]);
        let o = frames[4].odometry.unwrap();
        assert!((o.dpsi - 0.10).abs() < 1e-12, "{}", o.dpsi);
        assert!(
            o.Q[(2, 2)] > 0.05f64.powi(2),
            "variance raised: {}",
            o.Q[(2, 2)]
        );
        assert_eq!(frames[4].odometry.unwrap().dx, 0.2, "translation kept");
        // the next frame is judged against the replaced turn, and passes
        assert!((frames[5].odometry.unwrap().dpsi - 0.10).abs() < 1e-12);
        // a stricter acceleration flags the build-up too (frame 2: the first with a rate
        // before it); bad settings are refused
        let strict = OdometryScreen {
            max_yaw_accel: 1.0,
            k_sigma: 3.0,
        };
        let mut again = log();
        assert!(
            strict.apply(&mut again).contains(&2),
            "the build-up from 0.05 to 0.10 rad"
        );
        assert!(OdometryScreen {
            max_yaw_accel: f64::NAN,
            ..s
        }
        .validate()
        .unwrap_err()
        .contains("max_yaw_accel"));
    }
}
