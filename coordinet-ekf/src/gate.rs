//! Mahalanobis gating of measurements.
//!
//! Under a correct model the squared Mahalanobis distance `d² = νᵀ·S⁻¹·ν` of an innovation of
//! dimension `m` is χ²(m)-distributed, so rejecting `d²` above the 99.9% quantile discards one good
//! measurement in a thousand and every gross outlier. robot_localization gates with a threshold
//! given in standard deviations (`mahalanobis_threshold`, default infinite); here the threshold is
//! the χ² value itself, on by default.

use nalgebra::RealField;

/// The 99.9% quantiles of the χ² distribution with 1 to 15 degrees of freedom
/// (`scipy.stats.chi2.ppf(0.999, k)`).
pub const CHI_SQUARE_999: [f64; 15] = [
    10.828, 13.816, 16.266, 18.467, 20.515, 22.458, 24.322, 26.124, 27.877, 29.588, 31.264, 32.909, 34.528, 36.123,
    37.697,
];

/// The 99.9% χ² quantile for `dof` degrees of freedom (1 to 15), e.g. 22.458 for a 6-DoF pose.
#[must_use]
pub fn chi_square_999(dof: usize) -> Option<f64> {
    CHI_SQUARE_999.get(dof.checked_sub(1)?).copied()
}

/// How measurements are gated.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Gate<T> {
    /// Every valid measurement is applied (robot_localization's default).
    Disabled,
    /// Reject when `d²` exceeds the 99.9% χ² quantile of the measured dimension (the default:
    /// 22.458 for the 6-DoF pose, 16.266 for the planar x, y, yaw measurement).
    #[default]
    ChiSquare999,
    /// Reject when `d²` exceeds this value.
    Threshold(T),
}

impl<T: RealField + Copy> Gate<T> {
    /// The threshold on `d²` for a measurement of dimension `dof`, `None` when gating is off.
    #[must_use]
    pub fn threshold(&self, dof: usize) -> Option<T> {
        match *self {
            Gate::Disabled => None,
            Gate::ChiSquare999 => chi_square_999(dof).map(nalgebra::convert),
            Gate::Threshold(t) => Some(t),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thresholds() {
        assert_eq!(chi_square_999(6), Some(22.458));
        assert_eq!(chi_square_999(0), None);
        assert_eq!(chi_square_999(16), None);
        assert_eq!(Gate::<f32>::default().threshold(3), Some(16.266));
        assert_eq!(Gate::Threshold(5.0f64).threshold(6), Some(5.0));
        assert_eq!(Gate::<f64>::Disabled.threshold(6), None);
    }

    /// The table against the exact χ² survival function for integer degrees of freedom: each entry
    /// must leave 0.1% in the upper tail (to the 5 significant digits given).
    #[test]
    fn table_matches_exact_survival_function() {
        for (i, &q) in CHI_SQUARE_999.iter().enumerate() {
            let k = i + 1;
            let tail = chi_square_survival(q, k);
            assert!((tail - 1e-3).abs() < 1e-6, "dof {k}: P(X > {q}) = {tail}");
        }
    }

    /// `P(X > x)` for `X ~ χ²(k)`, closed forms for integer `k`.
    fn chi_square_survival(x: f64, k: usize) -> f64 {
        let half = x / 2.0;
        if k.is_multiple_of(2) {
            let (mut term, mut sum) = (1.0, 1.0);
            for i in 1..k / 2 {
                term *= half / i as f64;
                sum += term;
            }
            libm::exp(-half) * sum
        } else {
            let s = libm::sqrt(x);
            let pdf = libm::exp(-half) / libm::sqrt(2.0 * core::f64::consts::PI);
            let (mut term, mut sum) = (s, 0.0);
            for i in 1..=(k - 1) / 2 {
                if i > 1 {
                    term *= x / (2 * i - 1) as f64;
                }
                sum += term;
            }
            libm::erfc(s / core::f64::consts::SQRT_2) + 2.0 * pdf * sum
        }
    }
}
