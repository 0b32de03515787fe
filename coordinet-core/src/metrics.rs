//! The paper's evaluation metrics (section 4): per-frame translation and rotation errors, their median,
//! mean and maximum over a run, and the trajectory smoothness score `s` (section 4.3).
//!
//! Nothing here allocates: statistics work on caller slices (the median sorts the caller's slice in
//! place). Empty input or a NaN value gives `None` rather than a misleading number.

use crate::geom::{RealField, UnitQuaternion, Vector3, rotation_distance};

/// `true` for NaN (the only value not comparable with itself).
fn is_nan<T: PartialOrd>(x: &T) -> bool {
    x.partial_cmp(x).is_none()
}

/// Euclidean translation error in metres.
pub fn translation_error<T: RealField + Copy>(estimate: &Vector3<T>, truth: &Vector3<T>) -> T {
    (estimate - truth).norm()
}

/// Geodesic rotation error in degrees, in [0, 180].
pub fn rotation_error_deg<T: RealField + Copy>(estimate: &UnitQuaternion<T>, truth: &UnitQuaternion<T>) -> T {
    rotation_distance(estimate, truth) * nalgebra::convert::<f64, T>(180.0 / core::f64::consts::PI)
}

/// Median of `values`, sorting the slice in place (mean of the two middle values for even lengths).
///
/// `None` when empty or when any value is NaN.
pub fn median<T: RealField + Copy>(values: &mut [T]) -> Option<T> {
    if values.is_empty() || values.iter().any(|v| is_nan(v)) {
        return None;
    }
    // No NaN left, so partial_cmp is total here.
    values.sort_unstable_by(|a, b| a.partial_cmp(b).unwrap_or(core::cmp::Ordering::Equal));
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) * nalgebra::convert::<f64, T>(0.5)
    })
}

/// Arithmetic mean; `None` when empty or when any value is NaN.
pub fn mean<T: RealField + Copy>(values: &[T]) -> Option<T> {
    if values.is_empty() || values.iter().any(|v| is_nan(v)) {
        return None;
    }
    let sum = values.iter().fold(T::zero(), |acc, &v| acc + v);
    Some(sum / nalgebra::convert(values.len() as f64))
}

/// Largest value; `None` when empty or when any value is NaN.
pub fn max<T: RealField + Copy>(values: &[T]) -> Option<T> {
    if values.iter().any(|v| is_nan(v)) {
        return None;
    }
    values.iter().copied().reduce(|a, b| if b > a { b } else { a })
}

/// Summary of a set of per-frame errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats<T> {
    /// Number of values.
    pub count: usize,
    /// Median.
    pub median: T,
    /// Mean.
    pub mean: T,
    /// Maximum.
    pub max: T,
}

impl<T: RealField + Copy> ErrorStats<T> {
    /// Statistics of `values` (sorted in place); `None` when empty or when any value is NaN.
    pub fn from_values(values: &mut [T]) -> Option<Self> {
        let mean = mean(values)?;
        let max = max(values)?;
        let median = median(values)?;
        Some(ErrorStats { count: values.len(), median, mean, max })
    }
}

/// The paper's smoothness score (lower is smoother): the mean norm of the change between consecutive
/// unit direction vectors of travel,
/// `s = 1/(N−2) · Σ_{t=0}^{N−3} ‖ (T_{t+2} − T_{t+1})/‖T_{t+2} − T_{t+1}‖ − (T_{t+1} − T_t)/‖T_{t+1} − T_t‖ ‖`.
///
/// (The paper writes the upper summation limit as N−2, which would need `T_N`; with the 1/(N−2)
/// normaliser the sum has the N−2 terms written here.) Each term is in [0, 2].
///
/// A step of length `≤ min_step` has no direction: such a position is merged into the previous one
/// (a stationary vehicle neither adds nor removes smoothness), so two identical consecutive positions
/// never produce NaN. With `min_step = 0` only exactly repeated positions are merged; a value a little
/// above the position noise (e.g. 1 mm) is a sensible choice for real data. Returns `None` when fewer
/// than two directions remain (or a position is not finite).
pub fn smoothness<T: RealField + Copy>(positions: &[Vector3<T>], min_step: T) -> Option<T> {
    let mut iter = positions.iter();
    let mut anchor = *iter.next()?;
    let mut previous_direction: Option<Vector3<T>> = None;
    let (mut sum, mut count) = (T::zero(), 0usize);
    for p in iter {
        if p.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let step = p - anchor;
        let length = step.norm();
        if !(length > min_step) || length == T::zero() {
            continue;
        }
        let direction = step / length;
        if let Some(prev) = previous_direction {
            sum += (direction - prev).norm();
            count += 1;
        }
        previous_direction = Some(direction);
        anchor = *p;
    }
    if count == 0 { None } else { Some(sum / nalgebra::convert(count as f64)) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics() {
        let mut v = [3.0f64, 1.0, 2.0, 10.0];
        let s = ErrorStats::from_values(&mut v).unwrap();
        assert_eq!((s.count, s.median, s.mean, s.max), (4, 2.5, 4.0, 10.0));
        let mut odd = [5.0f32, -1.0, 2.0];
        assert_eq!(median(&mut odd), Some(2.0));
        assert_eq!(ErrorStats::<f64>::from_values(&mut []), None);
        assert_eq!(mean(&[1.0, f64::NAN]), None);
        assert_eq!(max::<f64>(&[]), None);
    }

    #[test]
    fn smoothness_of_line_turn_and_repeats() {
        let line: [Vector3<f64>; 4] = core::array::from_fn(|i| Vector3::new(i as f64, 0.0, 0.0));
        assert_eq!(smoothness(&line, 0.0), Some(0.0));
        // A right-angle turn: one term of norm √2 out of two.
        let turn = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(2.0, 0.0, 0.0),
            Vector3::new(2.0, 1.0, 0.0),
        ];
        assert!((smoothness(&turn, 0.0).unwrap() - core::f64::consts::SQRT_2 / 2.0).abs() < 1e-12);
        // Identical consecutive positions: merged, no NaN, same score as without them.
        let repeated = [turn[0], turn[1], turn[1], turn[2], turn[2], turn[2], turn[3]];
        assert_eq!(smoothness(&repeated, 0.0), smoothness(&turn, 0.0));
        // A reversal scores the maximum 2.
        let back = [Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.0)];
        assert_eq!(smoothness(&back, 0.0), Some(2.0));
        assert_eq!(smoothness(&line[..2], 0.0), None);
        assert_eq!(smoothness(&[turn[0]; 5], 0.0), None);
    }

    #[test]
    fn errors() {
        let a = crate::geom::quat_from_rpy(0.0f64, 0.0, 0.0);
        let b = crate::geom::quat_from_rpy(0.0f64, 0.0, core::f64::consts::FRAC_PI_2);
        assert!((rotation_error_deg(&a, &b) - 90.0).abs() < 1e-12);
        assert_eq!(translation_error(&Vector3::new(3.0, 4.0, 0.0), &Vector3::zeros()), 5.0);
    }
}
