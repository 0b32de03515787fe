//! The CoordConv coordinate channels: which constant planes are linear ramps, and their ranges.

/// The axis a coordinate plane ramps along.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Axis2 {
    X,
    Y,
}

/// `Some((lo, hi))` when the `h × w` plane `p` is `linspace(lo, hi, n)` along `axis` (`n` = `w`
/// for x, `h` for y) and constant across the other, within `1e-6 (1 + |lo| + |hi|)` or, for a
/// model promoted from float16, within half a float16 step of each value (the grid was rounded
/// to float16); a ramp must rise or fall (`lo != hi`) unless `n == 1`.
pub(super) fn grid(p: &[f32], h: usize, w: usize, axis: Axis2, float16: bool) -> Option<(f64, f64)> {
    let at = |i: usize| if axis == Axis2::X { i % w } else { i / w };
    let (n, last) = match axis {
        Axis2::X => (w, w.checked_sub(1)?),
        Axis2::Y => (h, h.checked_sub(1)? * w),
    };
    let (lo, hi) = (f64::from(*p.first()?), f64::from(*p.get(last)?));
    if lo == hi && n > 1 {
        return None;
    }
    let tol = 1e-6 * (1.0 + lo.abs() + hi.abs());
    let ramp = |i: usize| coordinet_core::nn::coordconv::linspace_at(lo, hi, n, at(i));
    let tol_at = |r: f64| if float16 { tol.max(half_float16_step(r)) } else { tol };
    let close = |i: usize, v: f32| {
        let r = ramp(i);
        (f64::from(v) - r).abs() <= tol_at(r)
    };
    (p.len() == h * w && p.iter().enumerate().all(|(i, &v)| close(i, v))).then_some((lo, hi))
}

/// Half the spacing of float16 values around `x` (the largest rounding error of storing `x` in
/// float16): `2^(e - 11)` for `|x|` in `[2^e, 2^(e+1))`, `2^-25` below the normal range.
fn half_float16_step(x: f64) -> f64 {
    let e = x.abs().log2().floor().max(-14.0);
    (e - 11.0).exp2()
}

/// `linspace(-1, 1, n)`, the usual coordinate channels (for error messages).
pub(super) fn linspace(n: usize) -> Vec<f64> {
    (0..n).map(|i| coordinet_core::nn::coordconv::linspace_at(-1.0, 1.0, n, i)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_float16_step_is_half_the_spacing_of_float16_values() {
        // float16 has 10 fraction bits: spacing 2^-10 in [1, 2), 2^-11 in [0.5, 1), 2^-24 subnormal.
        for (x, step) in [(1.0, 2f64.powi(-10)), (1.5, 2f64.powi(-10)), (0.75, 2f64.powi(-11)), (-3.0, 2f64.powi(-9))] {
            assert_eq!(half_float16_step(x), step / 2.0, "{x}");
        }
        assert_eq!(half_float16_step(0.0), 2f64.powi(-25));
        assert_eq!(half_float16_step(1e-7), 2f64.powi(-25));
    }

    #[test]
    fn a_float16_rounded_grid_is_a_grid_only_for_a_float16_model() {
        let (h, w) = (3, 7);
        // linspace(-1, 1, 7) rounded to float16 (±1/3, ±2/3 are not representable).
        let f16 = |v: f64| {
            let step = 2.0 * half_float16_step(v);
            ((v / step).round() * step) as f32
        };
        let plane: Vec<f32> =
            (0..h * w).map(|i| f16(coordinet_core::nn::coordconv::linspace_at(-1.0, 1.0, w, i % w))).collect();
        assert_eq!(grid(&plane, h, w, Axis2::X, true), Some((-1.0, 1.0)));
        assert_eq!(grid(&plane, h, w, Axis2::X, false), None, "off by up to 1.6e-4 > 1e-6 · 3");
        let mut bent = plane.clone();
        bent[2] += 1e-3;
        assert_eq!(grid(&bent, h, w, Axis2::X, true), None, "a real deviation is still refused");
    }
}
