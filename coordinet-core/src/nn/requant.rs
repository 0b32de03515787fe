//! Integer-only requantisation, in one place (as tract's `Scaler`): the reference
//! [`Requant`], its per-kernel prepared form [`PreparedRequant`] and the short [`FastRequant`].
//!
//! A real multiplier `m > 0` is represented as `multiplier * 2^(shift - 31)` with `multiplier` a
//! Q31 value in `[2^30, 2^31)` (or 0), exactly as TFLite's `QuantizeMultiplier` produces it.
//! [`Requant::apply`] is TFLite's `MultiplyByQuantizedMultiplier`: an optional left shift, then
//! gemmlowp's `SaturatingRoundingDoublingHighMul`, then `RoundingDivideByPOT`. Every int8 kernel
//! of this crate requantises with one of the three forms defined here; the assembly blocks of
//! [`crate::nn::dsp`] (`pointwise_block`, `dw_pixel_ssat8`) and its portable
//! `pointwise_requant_ssat8` spell out [`FastRequant::apply`] instruction for instruction. All forms equal [`Requant::apply`] bit for bit (tests below, and
//! the kernel-vs-reference proptests), so every target computes the same bits.
//!
//! [`Requant::from_real`] runs on the host (f64, export time); nothing on the device calls it in
//! an int8 path.

use crate::nn::dsp::smmlar;

/// A fixed-point multiplier: `x -> round(x * multiplier * 2^(shift - 31))` with gemmlowp rounding.
///
/// `#[repr(C)]` (multiplier then shift, 8 bytes) and `bytemuck::Pod`, so a blob's little-endian
/// `(i32, i32)` table can be viewed as `&[Requant]` without copying.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Requant {
    /// Q31 mantissa, in `[2^30, 2^31)` or exactly 0 (multiplier zero). Negative is invalid.
    pub multiplier: i32,
    /// Power-of-two exponent: `> 0` left shift before the multiply, `<= 0` rounding right shift
    /// after it. Valid range `[-31, 30]`.
    pub shift: i32,
}

/// gemmlowp `SaturatingRoundingDoublingHighMul`: `round(a * b / 2^31)`, ties toward +infinity,
/// saturating the single overflow case `a == b == i32::MIN`.
///
/// gemmlowp adds a nudge of `2^30` (or `1 - 2^30` when `a * b < 0`) and divides by `2^31`
/// truncating toward zero; for negative products truncation toward zero of `(ab + 1 - 2^30)`
/// equals the floor of `(ab + 2^30)`, so both signs reduce to one arithmetic shift (tested
/// against the literal formula below).
#[inline(always)]
pub fn saturating_rounding_doubling_high_mul(a: i32, b: i32) -> i32 {
    if a == i32::MIN && b == i32::MIN {
        return i32::MAX;
    }
    ((i64::from(a) * i64::from(b) + (1i64 << 30)) >> 31) as i32
}

/// gemmlowp `RoundingDivideByPOT`: `x / 2^exponent` rounded to nearest, ties away from zero.
/// `exponent` is clamped to `[0, 31]`.
#[inline(always)]
pub fn rounding_divide_by_pot(x: i32, exponent: i32) -> i32 {
    let e = exponent.clamp(0, 31) as u32;
    let mask: i32 = ((1i64 << e) - 1) as i32;
    let remainder = x & mask;
    let threshold = (mask >> 1) + i32::from(x < 0);
    (x >> e) + i32::from(remainder > threshold)
}

impl Requant {
    /// The multiplier 1 (identity).
    pub const IDENTITY: Self = Self { multiplier: 1 << 30, shift: 1 };

    /// `true` if the fields are in their documented ranges.
    pub fn is_valid(&self) -> bool {
        self.multiplier >= 0 && (-31..=30).contains(&self.shift)
    }

    /// TFLite's `MultiplyByQuantizedMultiplier(x, multiplier, shift)`.
    #[inline(always)]
    pub fn apply(self, x: i32) -> i32 {
        let left = self.shift.clamp(0, 30) as u32;
        let right = (-self.shift).clamp(0, 31);
        let shifted = x.saturating_mul(1i32 << left);
        rounding_divide_by_pot(saturating_rounding_doubling_high_mul(shifted, self.multiplier), right)
    }

    /// TFLite's `QuantizeMultiplier`: the `(multiplier, shift)` pair for a real multiplier
    /// `real >= 0` (host side, f64). `frexp`, then `round(q * 2^31)` (ties away from zero), a
    /// mantissa of exactly `2^31` renormalised, tiny values flushed to zero and shifts above 30
    /// saturated, as in TFLite. Returns `None` for a negative or non-finite input.
    pub fn from_real(real: f64) -> Option<Self> {
        if !real.is_finite() || real < 0.0 {
            return None;
        }
        if real == 0.0 {
            return Some(Self { multiplier: 0, shift: 0 });
        }
        let (q, mut shift) = libm::frexp(real);
        let mut q_fixed = libm::round(q * (1i64 << 31) as f64) as i64;
        if q_fixed == 1i64 << 31 {
            q_fixed /= 2;
            shift += 1;
        }
        if shift < -31 {
            shift = 0;
            q_fixed = 0;
        }
        if shift > 30 {
            shift = 30;
            q_fixed = (1i64 << 31) - 1;
        }
        Some(Self { multiplier: q_fixed as i32, shift })
    }

    /// The real multiplier this pair represents (for tests and diagnostics).
    pub fn to_real(self) -> f64 {
        f64::from(self.multiplier) * libm::pow(2.0, f64::from(self.shift) - 31.0)
    }
}

/// A validated [`Requant`] with its shift split, for kernels that apply one multiplier to many
/// accumulators; bit-identical to [`Requant::apply`] (proptest below), in fewer instructions:
///
/// - a valid multiplier is never `i32::MIN`, so the saturation case of
///   [`saturating_rounding_doubling_high_mul`] cannot occur and is not tested per value;
/// - `RoundingDivideByPOT(q, e)` for `e >= 1` equals `(((q + (q >> 31)) >> (e - 1)) + 1) >> 1`
///   (round half away from zero by two nested floor divisions; `q - 1` for negative `q`), which
///   cannot overflow because `|q| <= 2^31 - 2` after the high multiply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PreparedRequant {
    multiplier: i32,
    /// Left shift, `0..=30`.
    left: u32,
    /// Right shift minus one (`0..=30`), meaningful when `round`.
    right_minus_1: u32,
    /// `true` when there is a right shift (`shift < 0`).
    round: bool,
}

impl PreparedRequant {
    /// Prepares `r`; an invalid `r` (negative multiplier) becomes the zero multiplier.
    #[inline(always)]
    pub fn new(r: Requant) -> Self {
        Self::from_words(&[r.multiplier.max(0) as u32, r.shift.clamp(0, 30) as u32, (-r.shift).clamp(0, 31) as u32])
    }

    /// Packs into 3 words `[multiplier, left shift, right shift]` (for a kernel's scratch table).
    #[inline(always)]
    pub fn to_words(self) -> [u32; 3] {
        [self.multiplier as u32, self.left, if self.round { self.right_minus_1 + 1 } else { 0 }]
    }

    /// Unpacks [`Self::to_words`]. Words not written by `to_words` (shifts out of range, negative
    /// multiplier) give some result without panicking (shifts masked, additions wrapping).
    #[inline(always)]
    pub fn from_words(w: &[u32; 3]) -> Self {
        Self { multiplier: w[0] as i32, left: w[1].min(30), right_minus_1: w[2].wrapping_sub(1) & 31, round: w[2] != 0 }
    }

    /// Same result as [`Requant::apply`] for a valid requant.
    #[inline(always)]
    pub fn apply(self, x: i32) -> i32 {
        let x = if self.left == 0 { x } else { x.saturating_mul(1i32 << self.left) };
        let q = ((i64::from(x) * i64::from(self.multiplier) + (1i64 << 30)) >> 31) as i32;
        if !self.round {
            return q;
        }
        (q.wrapping_add(q >> 31) >> self.right_minus_1).wrapping_add(1) >> 1
    }
}

/// Largest right shift (`-Requant::shift`) [`FastRequant`] takes.
pub const MAX_RIGHT_SHIFT: i32 = 22;
/// A [`Requant`] plus output zero point in the short form the pointwise and depthwise kernels
/// use: `SMMLAR(2 acc, m, c + (2 acc >> 31)) >> e` with the per-channel constant
/// `c = 2^(e-1) + zp_out 2^e`, 4 instructions instead of ~20.
///
/// Why it is exact (checked by an exhaustive edge sweep and a proptest below): `SMMLAR(2x, m, r)
/// = r + floor((2xm + 2^31) / 2^32) = r + q` with `q = floor((xm + 2^30) / 2^31)`, gemmlowp's
/// `SaturatingRoundingDoublingHighMul` (its saturation case needs `x = m = i32::MIN`);
/// `RoundingDivideByPOT(q, e) = floor((q + 2^(e-1) - s) / 2^e)` with `s = 1` if `q < 0` (else 0),
/// and `s` may be taken from the sign of `x` instead, because the two differ only when `q = 0`,
/// where both give 0 for `e >= 1`; adding `zp_out 2^e` before the shift adds exactly `zp_out`
/// after it. `|q| <= 2^30` and `|c| < 2^29 + 2^21` for `e <= 22`, so nothing wraps, and
/// `|result| < 2^30` means the reference's saturating `+ zp_out` never saturates. The caller
/// guarantees `|acc| < 2^30`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FastRequant {
    multiplier: i32,
    /// `2^(e-1) + zp_out * 2^e`.
    addend: i32,
    /// `e`, in `1..=MAX_RIGHT_SHIFT`.
    shift: u32,
}

impl FastRequant {
    /// The fast form of `x -> r.apply(x) + zp_out`, or `None` when `r` is invalid, its shift is not
    /// in `-MAX_RIGHT_SHIFT..=-1` or `zp_out` is outside `[-128, 127]`.
    pub fn new(r: Requant, zp_out: i32) -> Option<Self> {
        if !r.is_valid() || !(-MAX_RIGHT_SHIFT..=-1).contains(&r.shift) || !(-128..=127).contains(&zp_out) {
            return None;
        }
        let e = (-r.shift) as u32;
        Some(Self { multiplier: r.multiplier, addend: (1 << (e - 1)) + zp_out * (1 << e), shift: e })
    }

    /// `r.apply(x) + zp_out` (exact, no saturation possible) for `acc2 = 2 x`, `|x| < 2^30`.
    /// Other inputs give some value without panicking.
    #[inline(always)]
    pub fn apply(self, acc2: i32) -> i32 {
        smmlar(acc2, self.multiplier, self.addend.wrapping_add(acc2 >> 31)) >> (self.shift & 31)
    }

    /// Packs into 3 words (for the scratch table).
    #[inline(always)]
    pub fn to_words(self) -> [u32; 3] {
        [self.multiplier as u32, self.addend as u32, self.shift]
    }

    /// Unpacks [`Self::to_words`].
    #[inline(always)]
    pub fn from_words(w: &[u32]) -> Self {
        let g = |i: usize| w.get(i).copied().unwrap_or(0);
        Self { multiplier: g(0) as i32, addend: g(1) as i32, shift: g(2) & 31 }
    }
}

/// The [`FastRequant`] of one convolution channel, or `None` unless `r` has the short form and
/// the exact accumulator stays within `|acc| < 2^30` (the form's precondition) for any input:
/// `|bias| + reduction_len * 2^15 < 2^30`, as every product `(x - zp) w` has `|x - zp| <= 255`
/// and `|w| <= 128`. The one place the int8 convolution kernels check this bound.
pub fn fast_requant_for_channel(r: Requant, zp_out: i32, bias: i32, reduction_len: usize) -> Option<FastRequant> {
    let products = (reduction_len as i64).saturating_mul(1 << 15);
    let fits = i64::from(bias).abs() < (1i64 << 30).saturating_sub(products);
    FastRequant::new(r, zp_out).filter(|_| fits)
}

/// A channel's words in a kernel's requantisation table: the [`FastRequant`] words when `fast`
/// (the kernel checked that the form applies) and the channel has them, else the
/// [`PreparedRequant`] words.
pub fn table_words(r: Requant, zp_out: i32, fast: bool) -> [u32; 3] {
    match FastRequant::new(r, zp_out) {
        Some(f) if fast => f.to_words(),
        _ => PreparedRequant::new(r).to_words(),
    }
}

/// Requantises an int32 accumulator to int8: `clamp(zp_out + requant(acc), act_min, act_max)`.
#[inline(always)]
pub fn requantize_to_i8(acc: i32, requant: Requant, output_zero_point: i32, act_min: i8, act_max: i8) -> i8 {
    let v = requant.apply(acc).saturating_add(output_zero_point);
    v.max(i32::from(act_min)).min(i32::from(act_max)) as i8
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    extern crate std;
    use std::vec::Vec;

    /// The reference `requant + zp` (as `reference::conv2d_i8` computes it before the clamp).
    fn slow(r: Requant, zp: i32, x: i32) -> i32 {
        r.apply(x).saturating_add(zp)
    }

    #[test]
    fn fast_requant_exhaustive_edges() {
        // Every supported shift, multiplier classes (ties of the high multiply at 2^30), output
        // zero points at the ends, dense accumulators around 0 (all rounding ties of both
        // steps) and around the +-2^30 limit.
        let ms = [0, 1, 3, 1 << 30, (1 << 30) + 1, 1_518_500_250, i32::MAX - 1, i32::MAX];
        let near_limit = ((1 << 30) - 3000..(1 << 30)).flat_map(|x: i32| [x, -x, -x - 1]);
        let xs: Vec<i32> = (-12_000..12_000).chain(near_limit).collect();
        for e in 1..=MAX_RIGHT_SHIFT {
            for m in ms {
                for zp in [-128, -1, 0, 127] {
                    let r = Requant { multiplier: m, shift: -e };
                    let f = FastRequant::new(r, zp).unwrap();
                    for &x in &xs {
                        assert_eq!(f.apply(2 * x), slow(r, zp, x), "x {x} m {m} e {e} zp {zp}");
                    }
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]

        #[test]
        fn fast_requant_equals_reference(
            m in prop_oneof![0i32..=i32::MAX, Just(i32::MAX), Just(1 << 30)],
            e in 1i32..=MAX_RIGHT_SHIFT,
            zp in -128i32..=127,
            x in prop_oneof![-(1i32 << 30) + 1..(1 << 30), -4096i32..4096],
        ) {
            let r = Requant { multiplier: m, shift: -e };
            prop_assert_eq!(FastRequant::new(r, zp).unwrap().apply(2 * x), slow(r, zp, x));
        }
    }

    #[test]
    fn fast_requant_declines_unsupported() {
        assert!(FastRequant::new(Requant { multiplier: 1 << 30, shift: 0 }, 0).is_none());
        assert!(FastRequant::new(Requant { multiplier: 1 << 30, shift: 3 }, 0).is_none());
        assert!(FastRequant::new(Requant { multiplier: 1 << 30, shift: -(MAX_RIGHT_SHIFT + 1) }, 0).is_none());
        assert!(FastRequant::new(Requant { multiplier: -1, shift: -3 }, 0).is_none());
        assert!(FastRequant::new(Requant { multiplier: 1 << 30, shift: -3 }, 128).is_none());
    }

    /// gemmlowp's SaturatingRoundingDoublingHighMul, literally.
    fn srdhm_literal(a: i32, b: i32) -> i32 {
        let overflow = a == b && a == i32::MIN;
        let ab = i64::from(a) * i64::from(b);
        let nudge: i64 = if ab >= 0 { 1 << 30 } else { 1 - (1 << 30) };
        let high = ((ab + nudge) / (1i64 << 31)) as i32;
        if overflow { i32::MAX } else { high }
    }

    #[test]
    fn srdhm_edge_cases() {
        for &(a, b) in &[
            (i32::MIN, i32::MIN),
            (i32::MIN, i32::MAX),
            (-(1 << 30), 1),
            (-(1 << 30) - 1, 1),
            (1 << 30, 1),
            (-1, 1 << 30),
            (0, i32::MIN),
            (i32::MAX, i32::MAX),
        ] {
            assert_eq!(saturating_rounding_doubling_high_mul(a, b), srdhm_literal(a, b), "{a} {b}");
        }
    }

    #[test]
    fn rdbpot_rounds_half_away_from_zero() {
        assert_eq!(rounding_divide_by_pot(5, 1), 3);
        assert_eq!(rounding_divide_by_pot(-5, 1), -3);
        assert_eq!(rounding_divide_by_pot(4, 1), 2);
        assert_eq!(rounding_divide_by_pot(-6, 2), -2);
        assert_eq!(rounding_divide_by_pot(-7, 2), -2);
        assert_eq!(rounding_divide_by_pot(i32::MIN, 31), -1);
        assert_eq!(rounding_divide_by_pot(i32::MAX, 31), 1);
        assert_eq!(rounding_divide_by_pot(17, 0), 17);
    }

    #[test]
    fn quantize_multiplier_matches_tflite_examples() {
        // 0.5 = 2^30 * 2^(0 - 31)
        assert_eq!(Requant::from_real(0.5), Some(Requant { multiplier: 1 << 30, shift: 0 }));
        assert_eq!(Requant::from_real(1.0), Some(Requant { multiplier: 1 << 30, shift: 1 }));
        assert_eq!(Requant::from_real(0.0), Some(Requant { multiplier: 0, shift: 0 }));
        assert_eq!(Requant::from_real(-1.0), None);
        assert_eq!(Requant::from_real(f64::NAN), None);
        // A mantissa that rounds up to 2^31 is renormalised.
        let r = Requant::from_real(1.0 - 1e-12).unwrap();
        assert_eq!(r, Requant { multiplier: 1 << 30, shift: 1 });
        // Tiny multipliers flush to zero, huge ones saturate.
        assert_eq!(Requant::from_real(1e-12).unwrap().multiplier, 0);
        assert_eq!(Requant::from_real(1e12).unwrap(), Requant { multiplier: i32::MAX, shift: 30 });
        assert_eq!(Requant::IDENTITY.apply(12345), 12345);
        assert_eq!(Requant::IDENTITY.apply(-7), -7);
    }

    #[test]
    fn golden_requant_values() {
        // Fixed inputs -> exact outputs (port to the on-target suite).
        let r = Requant { multiplier: 1_518_500_250, shift: -7 }; // ~ 0.0055243
        // Expected values from an independent Python transcription of gemmlowp.
        let cases = [
            (0, 0),
            (1000, 6),
            (-1000, -6),
            (89, 0),
            (90, 1), // 90 * 0.7071 = 63.6 -> 64, then 64 / 128 = 0.5 -> 1 (double rounding, as TFLite)
            (-91, -1),
            (123_456, 682),
            (i32::MAX, 11_863_283),
            (i32::MIN, -11_863_283),
            (-11_585, -64),
        ];
        for (x, want) in cases {
            assert_eq!(r.apply(x), want, "x = {x}");
        }
    }

    #[test]
    fn prepared_rounding_identity_dense() {
        // Every shift, every multiplier class, a dense range of accumulators plus the extremes.
        let xs = (-70_000i32..70_000).chain([i32::MIN, i32::MIN + 1, i32::MAX, i32::MAX - 1, 1 << 30, -(1 << 30)]);
        let ms = [0, 1, 1 << 30, (1 << 30) + 12_345, i32::MAX];
        for x in xs {
            for shift in [-31, -30, -17, -9, -2, -1, 0, 1, 5, 30] {
                for m in ms {
                    let r = Requant { multiplier: m, shift };
                    assert_eq!(PreparedRequant::new(r).apply(x), r.apply(x), "{x} {m} {shift}");
                }
            }
        }
    }

    proptest! {
        #[test]
        fn srdhm_equals_gemmlowp(a in any::<i32>(), b in any::<i32>()) {
            prop_assert_eq!(saturating_rounding_doubling_high_mul(a, b), srdhm_literal(a, b));
        }

        #[test]
        fn rdbpot_equals_real_rounding(x in any::<i32>(), e in 0i32..31) {
            let exact = f64::from(x) / libm::pow(2.0, f64::from(e));
            let want = libm::round(exact) as i64; // ties away from zero
            prop_assert_eq!(i64::from(rounding_divide_by_pot(x, e)), want);
        }

    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]

        #[test]
        fn prepared_requant_equals_apply(
            m in prop_oneof![0i32..=i32::MAX, Just(i32::MAX), Just(1 << 30), Just(0)],
            shift in -31i32..=30,
            x in prop_oneof![any::<i32>(), Just(i32::MIN), Just(i32::MAX), -3i32..3],
        ) {
            let r = Requant { multiplier: m, shift };
            prop_assert_eq!(PreparedRequant::new(r).apply(x), r.apply(x));
            let words = PreparedRequant::new(r).to_words();
            prop_assert_eq!(PreparedRequant::from_words(&words).apply(x), r.apply(x));
        }

        #[test]
        fn requant_approximates_real_product(m in 1e-6f64..0.999, x in -(1i32 << 22)..(1i32 << 22)) {
            let r = Requant::from_real(m).unwrap();
            prop_assert!(r.is_valid());
            prop_assert!((r.to_real() - m).abs() <= m * 1e-9);
            let got = f64::from(r.apply(x));
            prop_assert!((got - f64::from(x) * m).abs() <= 1.0, "{} vs {}", got, f64::from(x) * m);
        }
    }
}
