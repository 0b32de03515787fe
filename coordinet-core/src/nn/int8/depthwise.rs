//! Optimised int8 depthwise convolution (one input channel per group, weights HWO).
//!
//! Bit-exact with [`crate::nn::reference::conv2d_i8`]. Per output pixel the rows of the in-bounds
//! taps (input pixel HWC, weight tap HWO) are gathered once (taps in the padding are skipped, so
//! borders need no special case); then 4 channels at a time are accumulated in registers over
//! all taps: one word load each, `SXTB16` into even/odd channel pairs, `SSUB16` for the input
//! zero point, `SMLABB`/`SMLATT` into the 4 accumulators, and requantised with multipliers
//! prepared once per call (in scratch): when every channel allows it (`fast_requant_applies`),
//! in the short [`FastRequant`] form of the pointwise kernel (`SMMLAR` + shift, ~5 instructions
//! per output), else as [`PreparedRequant`]. With the fast form, the int8 range as the clamp, no
//! LUT and no position bias, the whole pixel (all quads, requantisation and stores) is one
//! assembly block ([`crate::nn::dsp::dw_pixel_ssat8`]). Channel multipliers other than 1,
//! kernels with more than 16 taps and the channels past the last multiple of 4 are accumulated
//! one by one in scratch.
//!
//! Scratch: [`scratch_words`] = `4 * out_c` words (accumulators + prepared multipliers).

use super::Operands;
use super::epilogue::with_epilogue;
use crate::nn::conv_params::ConvI8Params;
use crate::nn::dsp::{MAX_TAPS, TapTable, dw_pixel_ssat8, dw_quad, pack_i16x2};
use crate::nn::requant::{FastRequant, PreparedRequant};
use crate::nn::shape::{Conv2dGeometry, ShapeError, valid_taps};
use core::num::NonZeroUsize;

/// `true` if [`depthwise_i8`] handles this geometry: one input channel per group (HWO weights),
/// any channel multiplier.
pub(super) fn handles(g: &Conv2dGeometry) -> bool {
    g.is_depthwise()
}

/// Scratch words [`depthwise_i8`] needs.
pub(super) fn scratch_words(g: &Conv2dGeometry) -> usize {
    4 * g.out_c
}

/// The depthwise kernel; geometry, lengths and scratch size checked by the caller
/// (the dispatcher, [`crate::nn::conv2d_i8`]). `Err` only for a geometry the validation
/// rejects (a zero channel multiplier).
pub(super) fn depthwise_i8(g: &Conv2dGeometry, params: &ConvI8Params<'_>, ops: Operands<'_>) -> Result<(), ShapeError> {
    // `out_c` is a positive multiple of `groups` in a validated geometry.
    let mult = NonZeroUsize::new(g.out_per_group()).ok_or(ShapeError::GroupsMismatch)?;
    // One copy of the loop nest per activation kind and requantisation form, so the per-value
    // work is the requantisation, one clamp and one store.
    if fast_requant_applies(g, params, ops.bias) {
        // |acc| < 2^30 (checked), so `2 acc` is exact; `FastRequant` includes `zp_out`. With the
        // whole int8 range as the clamp, a pixel is one assembly block (`ssat_pixel`).
        let rq = |a: i32, w: &[u32; 3]| FastRequant::from_words(w).apply(a.wrapping_mul(2));
        with_epilogue!(params, |finish, full| dw_impl(g, mult, params, ops, true, full, |a, w| finish(rq(a, w))));
        return Ok(());
    }
    let zp_out = params.output_zero_point;
    let rq = |a: i32, w: &[u32; 3]| PreparedRequant::from_words(w).apply(a).saturating_add(zp_out);
    with_epilogue!(params, |finish, _full| dw_impl(g, mult, params, ops, false, false, |a, w| finish(rq(a, w))));
    Ok(())
}

/// `true` if every channel can use [`FastRequant`]: no position bias, a right shift in its
/// range, and `|bias| + taps * 2^15 < 2^30` (`|x - zp| <= 255`, `|w| <= 128`), so the exact
/// accumulator satisfies `|acc| < 2^30`.
fn fast_requant_applies(g: &Conv2dGeometry, params: &ConvI8Params<'_>, bias: &[i32]) -> bool {
    let taps = (g.k_h as i64).saturating_mul(g.k_w as i64);
    let limit = (1i64 << 30) - taps.saturating_mul(1 << 15);
    params.position_bias.is_none()
        && params.requant.iter().all(|&r| FastRequant::new(r, params.output_zero_point).is_some())
        && bias.iter().all(|&b| i64::from(b).abs() < limit)
}

/// `mult`: the channel multiplier `out_c / groups`.
#[inline(always)]
fn dw_impl(
    g: &Conv2dGeometry,
    mult: NonZeroUsize,
    params: &ConvI8Params<'_>,
    ops: Operands<'_>,
    fast: bool,
    ssat_pixel: bool,
    finish: impl Fn(i32, &[u32; 3]) -> i8,
) {
    let Operands { input, weights, bias, output, scratch } = ops;
    let c_all = g.out_c;
    let c_in = g.in_c;
    let zp = params.input_zero_point;
    let zp_pair = pack_i16x2(zp as i16, zp as i16);
    let (acc_all, prepared) = scratch.split_at_mut(c_all.min(scratch.len()));
    let prepared = prepared.as_chunks_mut::<3>().0;
    for (p, &r) in prepared.iter_mut().zip(params.requant) {
        *p = match FastRequant::new(r, params.output_zero_point) {
            Some(f) if fast => f.to_words(),
            _ => PreparedRequant::new(r).to_words(),
        };
    }
    let quads = if mult.get() == 1 { c_all / 4 } else { 0 };
    for oy in 0..g.out_h {
        let (ky0, ky1) = valid_taps(oy, g.stride_h, g.dilation_h, g.pad_top, g.k_h, g.in_h);
        for ox in 0..g.out_w {
            let (kx0, kx1) = valid_taps(ox, g.stride_w, g.dilation_w, g.pad_left, g.k_w, g.in_w);
            let p = oy * g.out_w + ox;
            let Some(out_px) = output.get_mut(p * c_all..(p + 1) * c_all) else { continue };
            let pb = params.position_bias.and_then(|pb| pb.get(p * c_all..(p + 1) * c_all));
            let nv = (ky1 - ky0) * (kx1 - kx0);
            let fast = quads > 0 && nv <= MAX_TAPS;
            let mut table = TapTable::new(input.len(), weights.len(), 4 * quads);
            if fast {
                for ky in ky0..ky1 {
                    let iy = oy * g.stride_h + ky * g.dilation_h - g.pad_top;
                    for kx in kx0..kx1 {
                        let ix = ox * g.stride_w + kx * g.dilation_w - g.pad_left;
                        table.push((iy * g.in_w + ix) * c_in, (ky * g.k_w + kx) * c_all);
                    }
                }
            }
            let c_done = if fast && table.taps().len() == nv {
                // Register accumulators, 4 channels at a time over all taps, then requantise.
                if ssat_pixel && nv > 0 && pb.is_none() {
                    // Whole pixel in assembly (fast requantisation, int8 saturation = the clamp).
                    dw_pixel_ssat8(input, weights, &table, quads, zp_pair, bias, prepared, out_px);
                    4 * quads
                } else {
                    let chunks = out_px.as_chunks_mut::<4>().0.iter_mut().zip(prepared.as_chunks::<4>().0);
                    let bias4 = bias.as_chunks::<4>().0;
                    let pb4 = pb.map(|p| p.as_chunks::<4>().0);
                    for (q, ((out, rq), b)) in chunks.zip(bias4).enumerate().take(quads) {
                        let mut acc = b.map(|v| v as u32);
                        if let Some(p) = pb4.and_then(|p| p.get(q)) {
                            for (a, &v) in acc.iter_mut().zip(p) {
                                *a = (*a as i32).wrapping_add(v) as u32;
                            }
                        }
                        if nv > 0 {
                            dw_quad(input, weights, &table, 4 * q, zp_pair, &mut acc);
                        }
                        out[0] = finish(acc[0] as i32, &rq[0]);
                        out[1] = finish(acc[1] as i32, &rq[1]);
                        out[2] = finish(acc[2] as i32, &rq[2]);
                        out[3] = finish(acc[3] as i32, &rq[3]);
                    }
                    4 * quads
                }
            } else {
                0
            };
            if c_done == c_all {
                continue;
            }
            // Remaining channels (all of them for a channel multiplier or a large kernel),
            // accumulated in scratch.
            for (c, a) in acc_all.iter_mut().enumerate().skip(c_done) {
                let b = bias.get(c).copied().unwrap_or(0);
                *a = b.wrapping_add(pb.and_then(|pb| pb.get(c)).copied().unwrap_or(0)) as u32;
            }
            for ky in ky0..ky1 {
                let iy = oy * g.stride_h + ky * g.dilation_h - g.pad_top;
                for kx in kx0..kx1 {
                    let ix = ox * g.stride_w + kx * g.dilation_w - g.pad_left;
                    let xo = (iy * g.in_w + ix) * c_in;
                    let wo = (ky * g.k_w + kx) * c_all;
                    let (Some(xs), Some(ws)) = (input.get(xo..xo + c_in), weights.get(wo..wo + c_all)) else {
                        continue;
                    };
                    for (o, (a, &w)) in acc_all.iter_mut().zip(ws).enumerate().skip(c_done) {
                        let x = xs.get(o / mult).copied().map_or(zp, i32::from);
                        *a = (*a as i32).wrapping_add((x - zp) * i32::from(w)) as u32;
                    }
                }
            }
            let outs = out_px.iter_mut().zip(acc_all.iter()).zip(prepared.iter()).skip(c_done);
            for ((y, &a), rq) in outs {
                *y = finish(a as i32, rq);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::vec::Vec;

    use proptest::prelude::*;

    use super::*;
    use crate::nn::requant::{MAX_RIGHT_SHIFT, Requant};
    use crate::nn::test_support::{Xorshift, assert_int8_matches_reference, plain_i8_params};

    /// Depthwise with every channel in the [`FastRequant`] form (the general conformance tests
    /// mix both forms): asserts that the fast form applies, then optimised == reference.
    fn case(g: &Conv2dGeometry, seed: u64, act: u8) {
        let mut rng = Xorshift::new(seed);
        let input = rng.bytes(g.input_len());
        let weights = rng.bytes(g.weight_len());
        let bias: Vec<i32> = (0..g.out_c).map(|_| i32::from(rng.byte()) * 1021).collect();
        let requant: Vec<Requant> = (0..g.out_c)
            .map(|o| Requant {
                multiplier: (1 << 30) + ((o as i64 * 70_001_537) % (1 << 30)) as i32,
                shift: -1 - (o as i32 * 5) % MAX_RIGHT_SHIFT,
            })
            .collect();
        let lut: [i8; 256] = core::array::from_fn(|i| (i as u8).wrapping_mul(91) as i8);
        let (a, b) = (rng.byte(), rng.byte());
        let params = ConvI8Params {
            input_zero_point: i32::from(rng.byte()),
            output_zero_point: i32::from(rng.byte()),
            requant: &requant,
            act_min: if act == 0 { -128 } else { a.min(b) },
            act_max: if act == 0 { 127 } else { a.max(b) },
            lut: (act == 2).then_some(&lut),
            position_bias: None,
        };
        assert!(fast_requant_applies(g, &params, &bias));
        assert_int8_matches_reference(g, &params, &input, &weights, &bias);
    }

    #[test]
    fn fast_requant_declined_when_bias_or_shift_out_of_range() {
        let g = Conv2dGeometry::simple(3, 3, 4, 4, 3, 1, 1).with_groups(4);
        let rq = [Requant { multiplier: 1 << 30, shift: -3 }; 4];
        let p = plain_i8_params(&rq);
        assert!(fast_requant_applies(&g, &p, &[0; 4]));
        assert!(!fast_requant_applies(&g, &p, &[0, 1 << 30, 0, 0]));
        let rq0 = [Requant { multiplier: 1 << 30, shift: 0 }; 4];
        assert!(!fast_requant_applies(&g, &ConvI8Params { requant: &rq0, ..p }, &[0; 4]));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        #[test]
        fn depthwise_fast_requant_bit_exact(
            in_h in 1usize..8, in_w in 1usize..10, c in 1usize..20, mult in 1usize..3,
            stride in 1usize..3, pad in 0usize..3, act in 0u8..3, seed in any::<u64>(),
        ) {
            let g = Conv2dGeometry::simple(in_h, in_w, c, c * mult, 3, stride, pad).with_groups(c);
            if g.validate().is_ok() {
                case(&g, seed, act);
            }
        }
    }
}
