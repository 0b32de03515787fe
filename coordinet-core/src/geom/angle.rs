//! Angle wrapping.

use super::RealField;

/// Wraps an angle into (−π, π].
///
/// Finite inputs give finite outputs; `wrap_angle(π) == π` and `wrap_angle(−π) == π`. Non-finite
/// inputs are returned unchanged (NaN stays NaN), so callers can detect them.
///
/// # Example
/// ```
/// use coordinet_core::geom::wrap_angle;
/// let a = wrap_angle(3.0 * core::f32::consts::PI / 2.0);
/// assert!((a + core::f32::consts::FRAC_PI_2).abs() < 1e-6);
/// ```
#[must_use]
pub fn wrap_angle<T: RealField + Copy>(angle: T) -> T {
    if !angle.is_finite() {
        return angle;
    }
    let pi = T::pi();
    if angle > -pi && angle <= pi {
        return angle;
    }
    let two_pi = T::two_pi();
    // r in [0, 2π) (up to rounding), then shift into (−π, π].
    let mut r = angle - two_pi * (angle / two_pi).floor();
    if r > pi {
        r -= two_pi;
    }
    if r <= -pi {
        r += two_pi;
    }
    // Rounding can land exactly on the excluded end.
    if r <= -pi { pi } else { r.min(pi) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    #[test]
    fn wraps_into_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-3.5 * PI) - 0.5 * PI).abs() < 1e-12);
        assert_eq!(wrap_angle(0.25), 0.25);
        assert!(wrap_angle(f64::NAN).is_nan());
        for k in -1000..1000 {
            let a = k as f64 * 0.37;
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            assert!(((a - w) / (2.0 * PI)).round() * 2.0 * PI - (a - w) < 1e-9);
        }
        let w = wrap_angle(1e30f32);
        assert!(w.is_finite() && w > -core::f32::consts::PI && w <= core::f32::consts::PI);
    }
}
