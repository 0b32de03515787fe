//! Optimised int8 depthwise convolution (one input channel per group, weights HWO).
//!
//! Bit-exact with [`crate::nn::reference::conv2d_i8`]. Per output pixel the rows of the in-bounds
//! taps (input pixel HWC, weight tap HWO) are gathered once (taps in the padding are skipped, so
//! borders need no special case); then 4 channels at a time are accumulated in registers over
//! all taps: one word load each, `SXTB16` into even/odd channel pairs, `SSUB16` for the input
//! zero point, `SMLABB`/`SMLATT` into the 4 accumulators, and requantised with multipliers
//! prepared once per call (in scratch). Channel multipliers other than 1, kernels with more than
//! 16 taps and the channels past the last multiple of 4 are accumulated one by one in scratch.
//!
//! Scratch: [`scratch_words`] = `4 * out_c` words (accumulators + prepared multipliers).

use crate::nn::conv_params::ConvI8Params;
use crate::nn::dsp::{MAX_TAPS, TapTable, dw_quad, pack_i16x2};
use crate::nn::requant::PreparedRequant;
use crate::nn::shape::{Conv2dGeometry, valid_taps};

/// `true` if [`depthwise_i8`] handles this geometry: one input channel per group (HWO weights),
/// any channel multiplier.
pub(crate) fn handles(g: &Conv2dGeometry) -> bool {
    g.is_depthwise()
}

/// Scratch words [`depthwise_i8`] needs.
pub(crate) fn scratch_words(g: &Conv2dGeometry) -> usize {
    4 * g.out_c
}

/// The depthwise kernel; geometry, lengths and scratch size checked by the caller
/// ([`crate::nn::conv2d_i8`]).
pub(crate) fn depthwise_i8(
    g: &Conv2dGeometry,
    params: &ConvI8Params<'_>,
    input: &[i8],
    weights: &[i8],
    bias: &[i32],
    output: &mut [i8],
    scratch: &mut [u32],
) {
    // One copy of the loop nest per activation kind, so the per-value work is the
    // requantisation, one clamp and one store.
    let (zp_out, lo, hi) = (params.output_zero_point, i32::from(params.act_min), i32::from(params.act_max));
    let rq = |a: i32, w: &[u32; 3]| PreparedRequant::from_words(w).apply(a).saturating_add(zp_out);
    match params.lut {
        None if lo == -128 && hi == 127 => {
            dw_impl(g, params, input, weights, bias, output, scratch, |a, w| rq(a, w).clamp(-128, 127) as i8)
        }
        None => dw_impl(g, params, input, weights, bias, output, scratch, |a, w| rq(a, w).max(lo).min(hi) as i8),
        Some(t) => dw_impl(g, params, input, weights, bias, output, scratch, |a, w| {
            crate::nn::activation::lut_lookup(t, rq(a, w).max(lo).min(hi) as i8)
        }),
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn dw_impl(
    g: &Conv2dGeometry,
    params: &ConvI8Params<'_>,
    input: &[i8],
    weights: &[i8],
    bias: &[i32],
    output: &mut [i8],
    scratch: &mut [u32],
    finish: impl Fn(i32, &[u32; 3]) -> i8,
) {
    let c_all = g.out_c;
    let c_in = g.in_c;
    let mult = g.out_per_group();
    let zp = params.input_zero_point;
    let zp_pair = pack_i16x2(zp as i16, zp as i16);
    let (acc_all, prepared) = scratch.split_at_mut(c_all.min(scratch.len()));
    let prepared = prepared.as_chunks_mut::<3>().0;
    for (p, &r) in prepared.iter_mut().zip(params.requant) {
        *p = PreparedRequant::new(r).to_words();
    }
    let quads = if mult == 1 { c_all / 4 } else { 0 };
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
                let chunks = out_px.as_chunks_mut::<4>().0.iter_mut().zip(prepared.as_chunks::<4>().0);
                for (q, (out, rq)) in chunks.enumerate().take(quads) {
                    let c = 4 * q;
                    let mut acc = [0u32; 4];
                    let b = bias.get(c..c + 4).unwrap_or(&[0; 4]);
                    for (a, &b) in acc.iter_mut().zip(b) {
                        *a = b as u32;
                    }
                    if let Some(pb) = pb.and_then(|pb| pb.get(c..c + 4)) {
                        for (a, &b) in acc.iter_mut().zip(pb) {
                            *a = (*a as i32).wrapping_add(b) as u32;
                        }
                    }
                    if nv > 0 {
                        dw_quad(input, weights, &table, c, zp_pair, &mut acc);
                    }
                    for ((y, &a), rq) in out.iter_mut().zip(&acc).zip(rq) {
                        *y = finish(a as i32, rq);
                    }
                }
                4 * quads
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
