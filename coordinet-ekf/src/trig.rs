//! `sin` and `cos` of one angle for the motion model and the rotation covariance.
//!
//! `libm`'s `sinf`/`cosf` (what nalgebra's `f32::sin_cos` calls without `std`) evaluate their
//! kernels in `f64`; on a single-precision FPU (Cortex-M4F/M7 with `thumbv7em-none-eabihf`) every
//! `f64` operation is a software routine, and the three `sin_cos` of each prediction plus the one of
//! each measurement cost ~4,000 instructions. For single precision [`sin_cos`] therefore uses the
//! Cephes `sinf`/`cosf` algorithm in `f32` arithmetic: reduction by the nearest multiple `k` of π/2
//! with π/2 split in three parts (Cody–Waite; `k·DP1` and `k·DP2` exact for `|k| < 2¹⁶`), then the
//! Cephes minimax polynomials on [−π/4, π/4] and the quadrant `k mod 4`. The tests bound its error
//! against `f64` sine and cosine at [`MAX_ABS_ERROR_F32`] over [−[`POLY_LIMIT`], [`POLY_LIMIT`]]
//! (every filter angle is wrapped into (−π, π]); outside that range, for NaN/∞, and for any scalar
//! with more than single precision (`f64`) it is `T::sin_cos`.

use nalgebra::RealField;

/// Largest `|x|` (rad) evaluated by the single-precision polynomial; beyond it `T::sin_cos`.
pub(crate) const POLY_LIMIT: f64 = 1024.0;

/// Bound on `|sin_cos(x) − (sin x, cos x)|` for `f32` inputs with `|x| <= POLY_LIMIT`, checked by the
/// tests against `f64` (the error of an `f32` result is at least half an ulp, 3·10⁻⁸ near 1).
#[cfg_attr(not(test), allow(dead_code))] // documents the tests' bound
pub(crate) const MAX_ABS_ERROR_F32: f64 = 1.5e-7;

/// `π/2 = DP1 + DP2 + DP3` (Cephes), `DP1` and `DP2` with few significant bits.
const DP1: f64 = 1.5703125;
const DP2: f64 = 4.837_512_969_970_703e-4;
const DP3: f64 = 7.549_789_954_891_882e-8;
/// `1.5·2²³`: adding and subtracting it rounds an `f32` of magnitude below 2²² to an integer.
const ROUND_MAGIC: f64 = 12_582_912.0;

/// `(sin x, cos x)`; see the module docs for the single-precision path.
#[inline]
pub(crate) fn sin_cos<T: RealField + Copy>(x: T) -> (T, T) {
    let c = |v: f64| -> T { nalgebra::convert(v) };
    // Folds to a constant: `true` only for single-precision scalars.
    let single = T::default_epsilon() > c(1e-10);
    if !single || !(x.abs() <= c(POLY_LIMIT)) {
        return x.sin_cos();
    }
    let magic = c(ROUND_MAGIC);
    let k = (x * c(core::f64::consts::FRAC_2_PI) + magic) - magic;
    let r = ((x - k * c(DP1)) - k * c(DP2)) - k * c(DP3);
    let z = r * r;
    let s = ((c(-1.951_529_589_1e-4) * z + c(8.332_160_873_6e-3)) * z - c(1.666_665_461_1e-1)) * z * r + r;
    let co =
        ((c(2.443_315_711_809_948e-5) * z - c(1.388_731_625_493_765e-3)) * z + c(4.166_664_568_298_827e-2)) * z * z
            - c(0.5) * z
            + T::one();
    // k mod 4 as k − 4·round(k/4) ∈ {−2, −1, 0, 1, 2} (exact: |k| < 2¹¹).
    let q = k - c(4.0) * ((k * c(0.25) + magic) - magic);
    if q == T::zero() {
        (s, co)
    } else if q == T::one() {
        (co, -s)
    } else if q == -T::one() {
        (-co, s)
    } else {
        (-s, -co)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err32(x: f32) -> f64 {
        let (s, c) = sin_cos(x);
        let xd = x as f64;
        ((s as f64) - xd.sin()).abs().max(((c as f64) - xd.cos()).abs())
    }

    /// Dense sweep of [−POLY_LIMIT, POLY_LIMIT] (4·10⁶ points in [−4, 4], 2·10⁶ beyond) plus the
    /// quadrant boundaries: the documented bound holds, and libm's
    /// `sinf`/`cosf` are within it too (the polynomial is not worse than what it replaces).
    #[test]
    fn single_precision_error_is_bounded() {
        let mut worst = 0.0f64;
        for i in 0..=4_000_000 {
            let x = (-4.0 + 8.0 * i as f64 / 4e6) as f32;
            worst = worst.max(err32(x));
        }
        let n = 2_000_000;
        for i in 0..=n {
            let x = (-POLY_LIMIT + 2.0 * POLY_LIMIT * i as f64 / n as f64) as f32;
            worst = worst.max(err32(x));
        }
        for k in -20..=20 {
            for d in [-1e-6, 0.0, 1e-6] {
                let x = (k as f64 * core::f64::consts::FRAC_PI_4 + d) as f32;
                worst = worst.max(err32(x));
                worst = worst.max(err32(f32::from_bits(x.to_bits() + 1)));
            }
        }
        assert!(worst <= MAX_ABS_ERROR_F32, "max error {worst:e}");
        let mut libm_worst = 0.0f64;
        for i in 0..=100_000 {
            let x = (-4.0 + 8.0 * i as f64 / 100_000.0) as f32;
            let xd = x as f64;
            let e = ((libm::sinf(x) as f64) - xd.sin()).abs().max(((libm::cosf(x) as f64) - xd.cos()).abs());
            libm_worst = libm_worst.max(e);
        }
        assert!(libm_worst <= MAX_ABS_ERROR_F32, "libm {libm_worst:e}");
    }

    #[test]
    fn f64_and_out_of_range_use_the_scalar_functions() {
        for x in [0.3f64, -2.9, 1e5] {
            assert_eq!(sin_cos(x), x.sin_cos());
        }
        for x in [2e3f32, -1e30] {
            assert_eq!(sin_cos(x), x.sin_cos());
        }
        let (s, c) = sin_cos(f32::NAN);
        assert!(s.is_nan() && c.is_nan());
        assert_eq!(sin_cos(0.0f32), (0.0, 1.0));
        let (s, c) = sin_cos(core::f32::consts::FRAC_PI_2);
        assert!((s - 1.0).abs() < 1e-7 && c.abs() < 1e-7);
    }
}
