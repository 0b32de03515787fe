//! Element-wise and channel ops: residual Add, channel-broadcast Mul (squeeze-excitation),
//! channel Concat and channel Slice, f32 and int8.
//!
//! int8 Add follows TFLite: both inputs shifted left by `left_shift` (20) and rescaled to a
//! common scale `2 * max(s_a, s_b)`, summed, then rescaled to the output. int8 Mul:
//! `y = zp_out + requant((a - zp_a) * (b - zp_b))` with multiplier `s_a * s_b / s_out`. Both clamp
//! to `[act_min, act_max]`.

use crate::nn::activation::{Activation, QuantParams};
use crate::nn::requant::{FastRequant, Requant};
use crate::nn::rows::row_pairs;
use crate::nn::shape::{ShapeError, check_len, elements};
use core::num::NonZeroUsize;

/// Residual add, f32: `out = act(a + b)`; all slices the same length.
pub fn add_f32(a: &[f32], b: &[f32], activation: Activation, out: &mut [f32]) -> Result<(), ShapeError> {
    check_len("b", a.len(), b.len())?;
    check_len("out", a.len(), out.len())?;
    for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
        *o = activation.apply(x + y);
    }
    Ok(())
}

/// `Some` if all three quantisations are valid (what both `from_quant` constructors require).
fn validate_all(q: [QuantParams; 3]) -> Option<()> {
    q.iter().all(|p| p.validate().is_ok()).then_some(())
}

/// Parameters of an int8 residual add (TFLite scheme); build with [`AddI8Params::from_quant`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct AddI8Params {
    /// Zero point of `a`.
    pub a_zero_point: i32,
    /// Zero point of `b`.
    pub b_zero_point: i32,
    /// Zero point of the output.
    pub out_zero_point: i32,
    /// Left shift applied to both inputs before rescaling, `[0, 20]` (TFLite uses 20).
    pub left_shift: i32,
    /// Multiplier of `a`: `s_a / (2 max(s_a, s_b))`.
    pub a_requant: Requant,
    /// Multiplier of `b`.
    pub b_requant: Requant,
    /// Output multiplier `2 max(s_a, s_b) / (2^left_shift s_out)`.
    pub out_requant: Requant,
    /// Output lower clamp.
    pub act_min: i8,
    /// Output upper clamp.
    pub act_max: i8,
}

impl AddI8Params {
    /// Host side: TFLite's parameter derivation from the three quantisations and a clamp.
    pub fn from_quant(a: QuantParams, b: QuantParams, out: QuantParams, act_min: i8, act_max: i8) -> Option<Self> {
        validate_all([a, b, out])?;
        let left_shift = 20;
        let twice_max = 2.0 * f64::from(a.scale.max(b.scale));
        Some(Self {
            a_zero_point: a.zero_point,
            b_zero_point: b.zero_point,
            out_zero_point: out.zero_point,
            left_shift,
            a_requant: Requant::from_real(f64::from(a.scale) / twice_max)?,
            b_requant: Requant::from_real(f64::from(b.scale) / twice_max)?,
            out_requant: Requant::from_real(twice_max / (f64::from(1u32 << left_shift) * f64::from(out.scale)))?,
            act_min,
            act_max,
        })
    }

    fn validate(&self) -> Result<(), ShapeError> {
        let zp_ok = |z: i32| (-128..=127).contains(&z);
        if zp_ok(self.a_zero_point)
            && zp_ok(self.b_zero_point)
            && zp_ok(self.out_zero_point)
            && (0..=20).contains(&self.left_shift)
            && self.a_requant.is_valid()
            && self.b_requant.is_valid()
            && self.out_requant.is_valid()
            && self.act_min <= self.act_max
        {
            Ok(())
        } else {
            Err(ShapeError::BadQuantization)
        }
    }
}

/// Residual add, int8 (integer only); all slices the same length.
pub fn add_i8(p: &AddI8Params, a: &[i8], b: &[i8], out: &mut [i8]) -> Result<(), ShapeError> {
    check_len("b", a.len(), b.len())?;
    check_len("out", a.len(), out.len())?;
    p.validate()?;
    // On an x86-64 host with AVX2 the leading multiple of 8 elements runs 8 at a time (same
    // bits); the rest, and everything on the embedded targets, below.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    let (a, b, out) = {
        use crate::nn::x86_avx2::{OutputStage, add};
        let q = add::AddQuant {
            zero_points: [p.a_zero_point, p.b_zero_point],
            left_shift: p.left_shift,
            inputs: [p.a_requant, p.b_requant],
            output: p.out_requant,
            stage: OutputStage { zero_point: p.out_zero_point, min: i32::from(p.act_min), max: i32::from(p.act_max) },
        };
        let done = add::add_i8(&q, a, b, out);
        (a.get(done..).unwrap_or(&[]), b.get(done..).unwrap_or(&[]), out.get_mut(done..).unwrap_or(&mut []))
    };
    // Each input's rescaled term depends on its own byte only: two 256-entry tables (2 KiB of
    // stack, 512 multiplier applications per call) replace two of the three multiplier
    // applications per element, with the same values (Cortex-M7, sample model's adds: 97 → 42
    // instructions per element).
    let (ta, tb) = (add_term_table(p, p.a_requant, p.a_zero_point), add_term_table(p, p.b_requant, p.b_zero_point));
    let (lo, hi) = (i32::from(p.act_min), i32::from(p.act_max));
    // The short requantisation needs `|sum| < 2^30`: with TFLite's parameters each term is at
    // most `255 * 2^20 / 2` (input multipliers <= 1/2), checked here on the tables for any
    // validated parameters.
    let max_abs = |t: &[i32; 256]| t.iter().map(|v| i64::from(*v).abs()).max().unwrap_or(0);
    let fast = FastRequant::new(p.out_requant, p.out_zero_point).filter(|_| max_abs(&ta) + max_abs(&tb) < 1 << 30);
    if let Some(rq) = fast {
        let add = |x: i8, y: i8| rq.apply((ta[table_index(x)] + tb[table_index(y)]) * 2);
        if (lo, hi) == (-128, 127) {
            // A separate loop, so that the clamp is one `SSAT` on the DSP targets.
            for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
                *o = add(x, y).clamp(-128, 127) as i8;
            }
        } else {
            for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
                *o = add(x, y).clamp(lo, hi) as i8;
            }
        }
        return Ok(());
    }
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        let sum = ta[table_index(x)] + tb[table_index(y)];
        *o = crate::nn::requant::requantize_to_i8(sum, p.out_requant, p.out_zero_point, p.act_min, p.act_max);
    }
    Ok(())
}

/// `requant.apply((q - zero_point) << left_shift)` for every int8 `q`, at [`table_index`]`(q)`.
fn add_term_table(p: &AddI8Params, requant: Requant, zero_point: i32) -> [i32; 256] {
    core::array::from_fn(|i| requant.apply((i as i32 - 128 - zero_point) << p.left_shift))
}

/// The table slot of an int8 value: `q + 128`, as a `u8` so that no bounds check is needed.
#[inline(always)]
fn table_index(q: i8) -> usize {
    usize::from((q as u8) ^ 0x80)
}

/// Checks the lengths of a channel broadcast; returns the (non-zero) channel count.
fn check_broadcast(
    positions: usize,
    channels: usize,
    a: usize,
    b: usize,
    out: usize,
) -> Result<NonZeroUsize, ShapeError> {
    elements(&[positions, channels])?;
    check_len("a", positions * channels, a)?;
    check_len("b", channels, b)?;
    check_len("out", positions * channels, out)?;
    NonZeroUsize::new(channels).ok_or(ShapeError::ZeroDimension)
}

/// Channel-broadcast multiply, f32: `out[p][c] = act(a[p][c] * b[c])` (`[H,W,C] * [1,1,C]`).
pub fn mul_channel_broadcast_f32(
    positions: usize,
    channels: usize,
    a: &[f32],
    b: &[f32],
    activation: Activation,
    out: &mut [f32],
) -> Result<(), ShapeError> {
    let ch = check_broadcast(positions, channels, a.len(), b.len(), out.len())?;
    for (orow, arow) in row_pairs(out, ch, a, ch) {
        for ((o, x), s) in orow.iter_mut().zip(arow).zip(b) {
            *o = activation.apply(x * s);
        }
    }
    Ok(())
}

/// Parameters of an int8 multiply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct MulI8Params {
    /// Zero point of `a`.
    pub a_zero_point: i32,
    /// Zero point of `b`.
    pub b_zero_point: i32,
    /// Zero point of the output.
    pub out_zero_point: i32,
    /// `s_a * s_b / s_out`.
    pub requant: Requant,
    /// Output lower clamp.
    pub act_min: i8,
    /// Output upper clamp.
    pub act_max: i8,
}

impl MulI8Params {
    /// Host side: parameters from the three quantisations.
    pub fn from_quant(a: QuantParams, b: QuantParams, out: QuantParams, act_min: i8, act_max: i8) -> Option<Self> {
        validate_all([a, b, out])?;
        Some(Self {
            a_zero_point: a.zero_point,
            b_zero_point: b.zero_point,
            out_zero_point: out.zero_point,
            requant: Requant::from_real(f64::from(a.scale) * f64::from(b.scale) / f64::from(out.scale))?,
            act_min,
            act_max,
        })
    }
}

/// Channel-broadcast multiply, int8: `out[p][c] = clamp(zp + requant((a - zp_a)(b[c] - zp_b)))`.
pub fn mul_channel_broadcast_i8(
    positions: usize,
    channels: usize,
    p: &MulI8Params,
    a: &[i8],
    b: &[i8],
    out: &mut [i8],
) -> Result<(), ShapeError> {
    let ch = check_broadcast(positions, channels, a.len(), b.len(), out.len())?;
    let zp_ok = |z: i32| (-128..=127).contains(&z);
    if !(zp_ok(p.a_zero_point) && zp_ok(p.b_zero_point) && zp_ok(p.out_zero_point) && p.requant.is_valid())
        || p.act_min > p.act_max
    {
        return Err(ShapeError::BadQuantization);
    }
    // `|prod| <= 255 * 255 < 2^16`, so the short requantisation applies whenever its shift does.
    if let Some(rq) = FastRequant::new(p.requant, p.out_zero_point) {
        let (lo, hi) = (i32::from(p.act_min), i32::from(p.act_max));
        let mul = |x: i8, s: i8| rq.apply((i32::from(x) - p.a_zero_point) * (i32::from(s) - p.b_zero_point) * 2);
        for (orow, arow) in row_pairs(out, ch, a, ch) {
            if (lo, hi) == (-128, 127) {
                // A separate loop, so that the clamp is one `SSAT` on the DSP targets.
                for ((o, &x), &s) in orow.iter_mut().zip(arow).zip(b) {
                    *o = mul(x, s).clamp(-128, 127) as i8;
                }
            } else {
                for ((o, &x), &s) in orow.iter_mut().zip(arow).zip(b) {
                    *o = mul(x, s).clamp(lo, hi) as i8;
                }
            }
        }
        return Ok(());
    }
    for (orow, arow) in row_pairs(out, ch, a, ch) {
        for ((o, &x), &s) in orow.iter_mut().zip(arow).zip(b) {
            let prod = (i32::from(x) - p.a_zero_point) * (i32::from(s) - p.b_zero_point);
            *o = crate::nn::requant::requantize_to_i8(prod, p.requant, p.out_zero_point, p.act_min, p.act_max);
        }
    }
    Ok(())
}

/// One input of a channel concatenation: `[positions][channels]`.
#[derive(Debug, Clone, Copy)]
pub struct ConcatInput<'a, T> {
    /// The tensor, `positions * channels` values.
    pub data: &'a [T],
    /// Its channel count.
    pub channels: usize,
}

/// Channel concatenation (f32, or int8 when all inputs share the output quantisation):
/// `out[p] = [in_0[p], in_1[p], ...]`. `out` has `positions * sum(channels)` values.
pub fn concat_channels<T: Copy>(
    positions: usize,
    inputs: &[ConcatInput<'_, T>],
    out: &mut [T],
) -> Result<(), ShapeError> {
    let total: usize =
        inputs.iter().map(|i| i.channels).try_fold(0usize, |a, c| a.checked_add(c)).ok_or(ShapeError::TooLarge)?;
    elements(&[positions, total])?;
    for inp in inputs {
        elements(&[positions, inp.channels])?;
        check_len("concat input", positions * inp.channels, inp.data.len())?;
    }
    check_len("out", positions * total, out.len())?;
    // `total >= 1` (`elements` rejects 0).
    let total = NonZeroUsize::new(total).ok_or(ShapeError::ZeroDimension)?;
    for (p, orow) in out.chunks_exact_mut(total.get()).enumerate() {
        let mut rest = orow;
        for inp in inputs {
            let c = inp.channels;
            // Both exist (the lengths were checked above); `get` states it without a panic path.
            let src = inp.data.get(p * c..).and_then(|s| s.get(..c));
            let Some(((dst, tail), src)) = rest.split_at_mut_checked(c).zip(src) else {
                return Err(ShapeError::LengthMismatch {
                    what: "concat input",
                    expected: (p + 1) * c,
                    actual: inp.data.len(),
                });
            };
            dst.copy_from_slice(src);
            rest = tail;
        }
    }
    Ok(())
}

/// Requantises an int8 tensor to another quantisation (for a concat of differently quantised
/// inputs: call once per input into a scratch, or before the concat):
/// `out = clamp(out_zp + requant(x - in_zp))`, `requant = s_in / s_out`.
pub fn requantize_i8(
    in_zero_point: i32,
    out_zero_point: i32,
    requant: Requant,
    input: &[i8],
    out: &mut [i8],
) -> Result<(), ShapeError> {
    check_len("out", input.len(), out.len())?;
    if !(-128..=127).contains(&in_zero_point) || !(-128..=127).contains(&out_zero_point) || !requant.is_valid() {
        return Err(ShapeError::BadQuantization);
    }
    for (o, &x) in out.iter_mut().zip(input) {
        *o = crate::nn::requant::requantize_to_i8(i32::from(x) - in_zero_point, requant, out_zero_point, -128, 127);
    }
    Ok(())
}

/// Channel slice: `out[p] = input[p][start .. start + len]` from `[positions][in_channels]`.
pub fn slice_channels<T: Copy>(
    positions: usize,
    in_channels: usize,
    start: usize,
    len: usize,
    input: &[T],
    out: &mut [T],
) -> Result<(), ShapeError> {
    elements(&[positions, in_channels])?;
    if len == 0 || start.checked_add(len).is_none_or(|e| e > in_channels) {
        return Err(ShapeError::ChannelOutOfRange);
    }
    check_len("input", positions * in_channels, input.len())?;
    check_len("out", positions * len, out.len())?;
    // Both non-zero (`elements` and the range check above).
    let (Some(len_nz), Some(in_nz)) = (NonZeroUsize::new(len), NonZeroUsize::new(in_channels)) else {
        return Err(ShapeError::ZeroDimension);
    };
    for (orow, irow) in row_pairs(out, len_nz, input, in_nz) {
        // `start + len <= in_channels` (checked above).
        let src = irow.get(start..).and_then(|s| s.get(..len)).ok_or(ShapeError::ChannelOutOfRange)?;
        orow.copy_from_slice(src);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn add_i8_golden() {
        let qa = QuantParams { scale: 0.1, zero_point: -5 };
        let qb = QuantParams { scale: 0.05, zero_point: 3 };
        let qo = QuantParams { scale: 0.2, zero_point: 1 };
        let p = AddI8Params::from_quant(qa, qb, qo, -128, 127).unwrap();
        let a = [-128i8, -5, 0, 50, 127];
        let b = [127i8, 3, -100, 60, 127];
        let mut o = [0i8; 5];
        add_i8(&p, &a, &b, &mut o).unwrap();
        // real: a' = 0.1 (a + 5), b' = 0.05 (b - 3); out = (a' + b') / 0.2 + 1
        for i in 0..5 {
            let real = 0.1 * (f64::from(a[i]) + 5.0) + 0.05 * (f64::from(b[i]) - 3.0);
            let want = (real / 0.2 + 1.0).round().clamp(-128.0, 127.0);
            assert!((f64::from(o[i]) - want).abs() <= 1.0, "{i}: {} vs {want}", o[i]);
        }
        assert_eq!(o, [-30, 1, -22, 43, 98]);
    }

    extern crate std;

    proptest::proptest! {
        /// `mul_channel_broadcast_i8` (short requantisation where it applies) equals the
        /// general per-element formula for every pair of int8 values and random quantisations.
        #[test]
        fn mul_i8_equals_the_per_element_formula(
            sa in 1e-3f32..1.0, sb in 1e-4f32..1.0, so in 1e-3f32..1.0,
            za in -128i32..=127, zb in -128i32..=127, zo in -128i32..=127,
            lo in -128i8..=0, hi in 0i8..=127, full in proptest::bool::ANY,
        ) {
            let q = |scale, zero_point| QuantParams { scale, zero_point };
            let (lo, hi) = if full { (-128, 127) } else { (lo, hi) };
            let Some(p) = MulI8Params::from_quant(q(sa, za), q(sb, zb), q(so, zo), lo, hi) else { return Ok(()) };
            // 256 positions x 256 channels: every (a, b) pair once.
            let a: std::vec::Vec<i8> = (-128..=127).flat_map(|x| [x; 256]).collect();
            let b: std::vec::Vec<i8> = (-128..=127).collect();
            let mut o = std::vec![0i8; a.len()];
            mul_channel_broadcast_i8(256, 256, &p, &a, &b, &mut o).unwrap();
            for (i, &got) in o.iter().enumerate() {
                let (x, s) = (a[i], b[i % 256]);
                let prod = (i32::from(x) - p.a_zero_point) * (i32::from(s) - p.b_zero_point);
                let want = crate::nn::requant::requantize_to_i8(prod, p.requant, p.out_zero_point, lo, hi);
                proptest::prop_assert_eq!(got, want, "a {} b {}", x, s);
            }
        }

        /// The table form of `add_i8` equals TFLite's per-element formula (three multiplier
        /// applications per element) for every pair of int8 values and random quantisations.
        #[test]
        fn add_i8_tables_equal_the_per_element_formula(
            sa in 1e-3f32..1.0, sb in 1e-3f32..1.0, so in 1e-3f32..1.0,
            za in -128i32..=127, zb in -128i32..=127, zo in -128i32..=127,
            lo in -128i8..=0, hi in 0i8..=127, full in proptest::bool::ANY,
        ) {
            let q = |scale, zero_point| QuantParams { scale, zero_point };
            let (lo, hi) = if full { (-128, 127) } else { (lo, hi) };
            let Some(p) = AddI8Params::from_quant(q(sa, za), q(sb, zb), q(so, zo), lo, hi) else { return Ok(()) };
            let a: std::vec::Vec<i8> = (-128..=127).flat_map(|x| [x; 256]).collect();
            let b: std::vec::Vec<i8> = (0..256).flat_map(|_| -128..=127).collect();
            let mut o = std::vec![0i8; a.len()];
            add_i8(&p, &a, &b, &mut o).unwrap();
            for ((&x, &y), &got) in a.iter().zip(&b).zip(&o) {
                let xa = (i32::from(x) - p.a_zero_point) << p.left_shift;
                let yb = (i32::from(y) - p.b_zero_point) << p.left_shift;
                let sum = p.a_requant.apply(xa) + p.b_requant.apply(yb);
                let want = crate::nn::requant::requantize_to_i8(sum, p.out_requant, p.out_zero_point, p.act_min, p.act_max);
                proptest::prop_assert_eq!(got, want, "a {} b {}", x, y);
            }
        }
    }

    #[test]
    fn mul_concat_slice() {
        let mut o = [0f32; 4];
        mul_channel_broadcast_f32(2, 2, &[1.0, 2.0, 3.0, 4.0], &[10.0, 0.5], Activation::None, &mut o).unwrap();
        assert_eq!(o, [10.0, 1.0, 30.0, 2.0]);
        let p = MulI8Params::from_quant(
            QuantParams { scale: 0.5, zero_point: 0 },
            QuantParams { scale: 1.0 / 128.0, zero_point: -128 },
            QuantParams { scale: 0.5, zero_point: 0 },
            -128,
            127,
        )
        .unwrap();
        let mut q = [0i8; 4];
        mul_channel_broadcast_i8(2, 2, &p, &[10, -20, 100, 7], &[127, -64], &mut q).unwrap();
        assert_eq!(q, [20, -10, 127, 4]);
        let mut c = [0i8; 6];
        concat_channels(
            2,
            &[ConcatInput { data: &[1i8, 2], channels: 1 }, ConcatInput { data: &[3, 4, 5, 6], channels: 2 }],
            &mut c,
        )
        .unwrap();
        assert_eq!(c, [1, 3, 4, 2, 5, 6]);
        let mut s = [0i8; 2];
        slice_channels(2, 3, 1, 1, &c, &mut s).unwrap();
        assert_eq!(s, [3, 5]);
        assert_eq!(slice_channels(2, 3, 2, 2, &c, &mut s), Err(ShapeError::ChannelOutOfRange));
        let mut r = [0i8; 3];
        requantize_i8(0, 0, Requant::IDENTITY, &[-128, 0, 127], &mut r).unwrap();
        assert_eq!(r, [-128, 0, 127]);
    }
}
