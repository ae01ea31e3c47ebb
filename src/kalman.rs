//! The Kalman core shared by the EKF map ([`crate::slam`]) and the VISTA obstacle tracker
//! ([`crate::vista::tracker`]): the guarded innovation-covariance inverse, the Joseph-form
//! update and the normalised innovation squared (NIS). nalgebra throughout.
//!
//! The update is the textbook Joseph form, symmetrised:
//!
//! ```text
//! S = H P Hᵀ + R        K = P Hᵀ S⁻¹        x⁺ = x + K ν
//! P⁺ = ½ (A + Aᵀ),  A = (I − K H) P (I − K H)ᵀ + K R Kᵀ
//! ```
//!
//! For a scalar measurement (`M = 1`) the gain divides by `S` and the noise term is
//! `K Kᵀ · r`, the arithmetic of a scalar filter. The EKF map's joint update over the whole
//! state uses the same Joseph form rearranged for large, sparse `H` (`P += E Wᵀ + W Eᵀ`,
//! `E = ½ W S − C`, in [`crate::slam`]) and shares `symmetric_inverse` with it.
//!
//! ```
//! use nalgebra::{Matrix2, RowVector2, Vector1, Vector2, Matrix1};
//! use vigil::kalman::{joseph_update, nis};
//! let x = Vector2::new(0.0, 1.0);
//! let p = Matrix2::new(2.0, 0.5, 0.5, 1.0);
//! let h = RowVector2::new(1.0, 0.0); // observe the first component
//! let post = joseph_update(&x, &p, &Vector1::new(1.0), &h, &Matrix1::new(2.0)).unwrap();
//! assert!((post.x[0] - 0.5).abs() < 1e-12); // equal variances: halfway
//! assert!((post.p[(0, 0)] - 1.0).abs() < 1e-12);
//! assert!((post.nis - 0.25).abs() < 1e-12); // 1² / (2 + 2)
//! assert_eq!(post.nis, nis(&Vector1::new(1.0), &Matrix1::new(0.25)));
//! ```

#![warn(missing_docs)]

use nalgebra::{DMatrix, SMatrix, SVector};

/// Why a Kalman update could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum KalmanError {
    /// The innovation covariance has a NaN or infinite entry.
    #[error("innovation covariance S is not finite")]
    NonFinite,
    /// The innovation covariance is not positive definite (or, for `M > 1` in
    /// [`joseph_update`], not invertible).
    #[error("innovation covariance S is not positive definite")]
    NotPositiveDefinite,
}

/// The innovation covariance symmetrised, checked finite and positive definite, and its
/// inverse (Cholesky).
pub(crate) fn symmetric_inverse(
    s: DMatrix<f64>,
) -> Result<(DMatrix<f64>, DMatrix<f64>), KalmanError> {
    let s = 0.5 * (&s + s.transpose());
    if s.iter().any(|v| !v.is_finite()) {
        return Err(KalmanError::NonFinite);
    }
    let chol = s
        .clone()
        .cholesky()
        .ok_or(KalmanError::NotPositiveDefinite)?;
    Ok((s, chol.inverse()))
}

/// Normalised innovation squared `νᵀ S⁻¹ ν`.
pub fn nis<const M: usize>(nu: &SVector<f64, M>, s_inv: &SMatrix<f64, M, M>) -> f64 {
    (nu.transpose() * s_inv * nu)[(0, 0)]
}

/// The posterior of one update.
#[derive(Debug, Clone, PartialEq)]
pub struct Posterior<const N: usize> {
    /// Updated state `x + K ν`.
    pub x: SVector<f64, N>,
    /// Updated covariance (Joseph form, symmetrised). Not checked for positive
    /// definiteness: the caller decides what a failure means.
    pub p: SMatrix<f64, N, N>,
    /// Normalised innovation squared of the prior innovation.
    pub nis: f64,
}

/// One Joseph-form update of `(x, P)` with innovation `ν = z − h(x)`, measurement
/// Jacobian `H` and noise `R` (module doc). Errors when `S` is not usable: for `M = 1`
/// when `S` is NaN or not positive, otherwise when `S` has no inverse.
pub fn joseph_update<const N: usize, const M: usize>(
    x: &SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
    nu: &SVector<f64, M>,
    h: &SMatrix<f64, M, N>,
    r: &SMatrix<f64, M, M>,
) -> Result<Posterior<N>, KalmanError> {
    let pht = p * h.transpose();
    let s = h * pht + r;
    let (k, s_inv) = if M == 1 {
        let s0 = s[(0, 0)];
        if s0.is_nan() || s0 <= 0.0 {
            return Err(KalmanError::NotPositiveDefinite);
        }
        (pht / s0, SMatrix::<f64, M, M>::from_element(1.0 / s0))
    } else {
        let s_inv = s.try_inverse().ok_or(KalmanError::NotPositiveDefinite)?;
        (pht * s_inv, s_inv)
    };
    let ikh = SMatrix::<f64, N, N>::identity() - k * h;
    let noise = if M == 1 {
        k * k.transpose() * r[(0, 0)]
    } else {
        k * r * k.transpose()
    };
    let a = ikh * p * ikh.transpose() + noise;
    Ok(Posterior {
        x: x + k * nu,
        p: (a + a.transpose()) * 0.5,
        nis: nis(nu, &s_inv),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Matrix6, RowVector2, Vector6};
    use rand::{Rng, SeedableRng};

    fn spd6(rng: &mut impl Rng, scale: f64) -> Matrix6<f64> {
        let a = Matrix6::from_fn(|_, _| rng.gen_range(-1.0..1.0));
        a * a.transpose() * scale + Matrix6::identity() * 0.01
    }

    /// The obstacle tracker's update as it was written inline (H = I₆), bit for bit.
    #[test]
    fn identity_h_matches_the_trackers_inline_update_exactly() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        for _ in 0..200 {
            let p = spd6(&mut rng, 2.0);
            let r = spd6(&mut rng, 0.5);
            let x = Vector6::from_fn(|_, _| rng.gen_range(-10.0..10.0));
            let z = Vector6::from_fn(|_, _| rng.gen_range(-10.0..10.0));
            // inline reference
            let s = p + r;
            let s_inv = s.try_inverse().unwrap();
            let k = p * s_inv;
            let nu = z - x;
            let ik = Matrix6::identity() - k;
            let pp = ik * p * ik.transpose() + k * r * k.transpose();
            let pp = (pp + pp.transpose()) * 0.5;
            let xx = x + k * nu;
            let post = joseph_update(&x, &p, &nu, &Matrix6::identity(), &r).unwrap();
            assert_eq!(post.x, xx);
            assert_eq!(post.p, pp);
            assert_eq!(post.nis, (nu.transpose() * s_inv * nu)[(0, 0)]);
        }
    }

    /// The EKF map's scalar feature update as it was written inline, bit for bit.
    #[test]
    fn scalar_update_matches_the_ekf_feature_update_exactly() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(8);
        for _ in 0..500 {
            let a0 = rng.gen_range(-1.0..1.0);
            let pf0 = Matrix2::new(
                rng.gen_range(0.1..3.0),
                a0 * 0.05,
                a0 * 0.05,
                rng.gen_range(0.1..3.0),
            );
            let f0 = nalgebra::Vector2::new(rng.gen_range(0.0..5.0), rng.gen_range(-1.0..1.0));
            let rf = [rng.gen_range(0.01..1.0), rng.gen_range(0.01..1.0)];
            let zf = [rng.gen_range(0.0..5.0), rng.gen_range(-1.0..1.0)];
            for a in 0..2 {
                // inline reference
                let (mut f, mut pf) = (f0, pf0);
                let s = pf[(a, a)] + rf[a];
                let wv = pf.column(a) / s;
                let nu_a = zf[a] - f[a];
                f += wv * nu_a;
                let mut ikh = Matrix2::identity();
                ikh.set_column(a, &(ikh.column(a) - wv));
                pf = ikh * pf * ikh.transpose() + wv * wv.transpose() * rf[a];
                pf = 0.5 * (pf + pf.transpose());
                let mut h = RowVector2::zeros();
                h[a] = 1.0;
                let post = joseph_update(
                    &f0,
                    &pf0,
                    &nalgebra::Vector1::new(zf[a] - f0[a]),
                    &h,
                    &nalgebra::Matrix1::new(rf[a]),
                )
                .unwrap();
                assert_eq!(post.x, f);
                assert_eq!(post.p, pf);
            }
        }
    }

    #[test]
    fn joseph_equals_the_standard_form_and_stays_symmetric() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
        let p = spd6(&mut rng, 1.0);
        let r = Matrix2::new(0.3, 0.05, 0.05, 0.2);
        let h = nalgebra::SMatrix::<f64, 2, 6>::from_fn(|_, _| rng.gen_range(-1.0..1.0));
        let nu = nalgebra::Vector2::new(0.4, -0.3);
        let post = joseph_update(&Vector6::zeros(), &p, &nu, &h, &r).unwrap();
        let s = h * p * h.transpose() + r;
        let k = p * h.transpose() * s.try_inverse().unwrap();
        let standard = (Matrix6::identity() - k * h) * p;
        assert!((post.p - standard).abs().max() < 1e-12);
        assert_eq!(post.p, post.p.transpose());
        assert!(post.p.cholesky().is_some());
        assert!((post.nis - nis(&nu, &s.try_inverse().unwrap())).abs() < 1e-12);
    }

    #[test]
    fn unusable_innovation_covariances_are_errors() {
        let p = Matrix2::<f64>::zeros();
        let h = RowVector2::new(1.0, 0.0);
        let e = joseph_update(
            &nalgebra::Vector2::zeros(),
            &p,
            &nalgebra::Vector1::new(1.0),
            &h,
            &nalgebra::Matrix1::new(0.0),
        );
        assert_eq!(e.unwrap_err(), KalmanError::NotPositiveDefinite);
        let s = DMatrix::from_row_slice(2, 2, &[1.0, f64::NAN, 0.0, 1.0]);
        assert_eq!(symmetric_inverse(s).unwrap_err(), KalmanError::NonFinite);
        let s = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert_eq!(
            symmetric_inverse(s).unwrap_err(),
            KalmanError::NotPositiveDefinite
        );
        let (s, inv) =
            symmetric_inverse(DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 4.0])).unwrap();
        assert_eq!(s[(1, 1)], 4.0);
        assert!((inv[(1, 1)] - 0.25).abs() < 1e-15);
    }
}
