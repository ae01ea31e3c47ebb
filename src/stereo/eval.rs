//! Disparity evaluation against ground truth (Middlebury style): over pixels with ground
//! truth, the invalid fraction, bad-1 and bad-2 (|d − gt| > 1, > 2 px) over valid pixels,
//! and the same with invalid pixels counted as bad.

use super::StereoError;

/// Evaluation figures (fractions in [0, 1]).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EvalResult {
    /// Pixels with ground truth.
    pub pixels: usize,
    /// Of those, pixels where the disparity is valid.
    pub valid: usize,
    /// Fraction of ground-truth pixels without a valid disparity.
    pub invalid: f64,
    /// Over valid pixels.
    pub bad1: f64,
    /// Fraction of valid pixels with |d − gt| > 2 px.
    pub bad2: f64,
    /// Invalid counted as bad.
    pub bad1_all: f64,
    /// Like `bad2`, over all ground-truth pixels (invalid counted as bad).
    pub bad2_all: f64,
    /// Mean |d − gt| over valid pixels.
    pub mae: f64,
}

/// Compares `disp` with `gt` (same size; non-finite gt = no ground truth, non-finite
/// disparity = invalid).
pub fn evaluate(disp: &[f32], gt: &[f32]) -> Result<EvalResult, StereoError> {
    if disp.len() != gt.len() {
        return Err(StereoError::Param {
            field: "gt",
            reason: format!(
                "ground truth has {} pixels, disparity {}",
                gt.len(),
                disp.len()
            ),
        });
    }
    let (mut n, mut valid, mut b1, mut b2, mut sum) = (0usize, 0usize, 0usize, 0usize, 0f64);
    for (&d, &g) in disp.iter().zip(gt) {
        if !g.is_finite() {
            continue;
        }
        n += 1;
        if !d.is_finite() {
            continue;
        }
        valid += 1;
        let e = (d - g).abs() as f64;
        sum += e;
        b1 += (e > 1.0) as usize;
        b2 += (e > 2.0) as usize;
    }
    if n == 0 {
        return Err(StereoError::Param {
            field: "gt",
            reason: "no pixel has ground truth".into(),
        });
    }
    let inv = n - valid;
    let f = |a: usize, m: usize| if m == 0 { 0.0 } else { a as f64 / m as f64 };
    Ok(EvalResult {
        pixels: n,
        valid,
        invalid: f(inv, n),
        bad1: f(b1, valid),
        bad2: f(b2, valid),
        bad1_all: f(b1 + inv, n),
        bad2_all: f(b2 + inv, n),
        mae: if valid == 0 { 0.0 } else { sum / valid as f64 },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_bad_and_invalid() {
        let inf = f32::INFINITY;
        let gt = [10.0, 10.0, 10.0, 10.0, inf];
        let d = [10.5, 11.5, 13.0, inf, 3.0];
        let e = evaluate(&d, &gt).unwrap();
        assert_eq!((e.pixels, e.valid), (4, 3));
        assert!((e.invalid - 0.25).abs() < 1e-12);
        assert!((e.bad1 - 2.0 / 3.0).abs() < 1e-12);
        assert!((e.bad2 - 1.0 / 3.0).abs() < 1e-12);
        assert!((e.bad2_all - 0.5).abs() < 1e-12);
        assert!(evaluate(&d[..2], &gt).is_err());
    }
}
