//! χ² validation gates (eq. 14): an observation may come from a target only if
//! `d² = νᵀ S⁻¹ ν ≤ γ`, with `γ` the χ² quantile of the gate probability for the
//! observation's dimension.

use statrs::distribution::{ChiSquared, ContinuousCDF};

/// Gate thresholds for measurement dimensions 1–4 (computed once).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gate {
    probability: f64,
    gamma: [f64; 4],
}

/// χ² quantile `F⁻¹(p; dof)`.
pub fn chi2_quantile(p: f64, dof: f64) -> f64 {
    ChiSquared::new(dof)
        .expect("dof > 0")
        .inverse_cdf(p.clamp(1e-12, 1.0 - 1e-12))
}

impl Gate {
    /// Gates of probability `p` (0 < p < 1).
    pub fn new(p: f64) -> Self {
        let mut gamma = [0.0; 4];
        for (d, g) in gamma.iter_mut().enumerate() {
            *g = chi2_quantile(p, (d + 1) as f64);
        }
        Gate {
            probability: p,
            gamma,
        }
    }

    /// The gate probability the thresholds were computed for.
    pub fn probability(&self) -> f64 {
        self.probability
    }

    /// `γ` for dimension `dim` (1–4).
    pub fn gamma(&self, dim: usize) -> f64 {
        self.gamma[dim.clamp(1, 4) - 1]
    }

    /// Is `d2` inside the gate of dimension `dim`?
    pub fn accepts(&self, d2: f64, dim: usize) -> bool {
        d2 <= self.gamma(dim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi2_quantiles_match_tables() {
        let g = Gate::new(0.99);
        assert!((g.gamma(1) - 6.635).abs() < 1e-3);
        assert!((g.gamma(2) - 9.210).abs() < 1e-3);
        assert!((g.gamma(3) - 11.345).abs() < 1e-3);
        assert!((g.gamma(4) - 13.277).abs() < 1e-3);
        assert!(g.accepts(9.0, 2) && !g.accepts(9.3, 2));
        let g95 = Gate::new(0.95);
        assert!((g95.gamma(2) - 5.991).abs() < 1e-3);
    }
}
