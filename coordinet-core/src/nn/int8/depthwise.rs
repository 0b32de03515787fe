//! Optimised int8 depthwise convolution (one input channel per group, weights HWO).
//!
//! Bit-exact with [`crate::nn::reference::conv2d_i8`]. Two paths share one requantisation table
//! prepared once per call (in scratch): when every channel but at most 8 allows it
//! (`fast_requant_plan`; those few are recomputed afterwards, `recompute_slow_channels`),
//! the short [`FastRequant`] form of the pointwise kernel (`SMMLAR` + shift, ~5 instructions per
//! output), else [`PreparedRequant`].
//!
//! - **3x3 runs** (`runs_3x3_apply`: 3x3, dilation 1, channel multiplier 1, channels a multiple
//!   of 4, an int8 input zero point, fast requantisation, the int8 range as the clamp, no LUT,
//!   no position bias): every pixel, one quad of channels at a time (`dw_3x3_runs`). Per quad
//!   the weights are widened, doubled and paired by taps once ([`crate::nn::dsp::Dw3x3Quad`],
//!   on the stack) and the input zero point folded into the initial values (`2 (bias - zp sum
//!   w)`, an exact identity of the integer sum); the pixels whose window lies inside the input
//!   are one rectangle ([`crate::nn::dsp::dw3x3_run`]: per pixel 4 `SMLAD` tap pairs and one
//!   single tap, 97 instructions for 36 MACs), the border rows and columns are rectangles on a
//!   zero-point padded copy of the quad's input (`halo_runs`, a 768-byte stack buffer).
//! - **Everything else** (other kernels and epilogues): per output pixel the
//!   rows of the in-bounds taps (input pixel HWC, weight tap HWO) are gathered once (taps in the
//!   padding are skipped, so borders need no special case); then 4 channels at a time are
//!   accumulated in registers over all taps: one word load each, `SXTB16` into even/odd channel
//!   pairs, `SSUB16` for the input zero point, `SMLABB`/`SMLATT` into the 4 accumulators. With the
//!   fast form, the int8 range as the clamp, no LUT and no position bias, the whole pixel is one
//!   assembly block ([`crate::nn::dsp::dw_pixel_ssat8`]). Channel multipliers other than 1,
//!   kernels with more than 16 taps and the channels past the last multiple of 4 are accumulated
//!   one by one in scratch.
//!
//! Scratch: [`scratch_words`] = `4 * out_c` words (accumulators + prepared multipliers).

use super::Operands;
use super::epilogue::with_epilogue;
use crate::nn::conv_params::ConvI8Params;
use crate::nn::dsp::{
    Dw3x3Quad, Dw3x3Run, MAX_TAPS, TapTable, dw_pixel_ssat8, dw_quad, dw3x3_run, load_word, pack_i16x2,
};
use crate::nn::requant::{FastRequant, PreparedRequant, fast_requant_for_channel, table_words};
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

/// Which loop nest [`depthwise_i8`] may take for 3x3 layers (both give the same bits).
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Depthwise3x3 {
    /// The Cortex-M form where it applies ([`runs_3x3_apply`]): quads of channels along output
    /// rows with pre-widened weights ([`dw_3x3_runs`]).
    QuadRuns,
    /// Always the per-pixel loop ([`dw_impl`]), whose portable code vectorises over whole
    /// channel runs on the host (the x86-64 dispatcher's choice).
    #[cfg_attr(not(all(feature = "std", target_arch = "x86_64")), allow(dead_code))]
    PerPixel,
}

/// The depthwise kernel; geometry, lengths and scratch size checked by the caller
/// (the dispatcher, [`crate::nn::conv2d_i8`]). `Err` only for a geometry the validation
/// rejects (a zero channel multiplier).
pub(super) fn depthwise_i8(
    g: &Conv2dGeometry,
    params: &ConvI8Params<'_>,
    ops: Operands<'_>,
    path: Depthwise3x3,
) -> Result<(), ShapeError> {
    // `out_c` is a positive multiple of `groups` in a validated geometry.
    let mult = NonZeroUsize::new(g.out_per_group()).ok_or(ShapeError::GroupsMismatch)?;
    let Operands { input, weights, bias, output, scratch } = ops;
    let (acc_all, prepared) = scratch.split_at_mut(g.out_c.min(scratch.len()));
    let prepared = prepared.as_chunks_mut::<3>().0;
    // One copy of the loop nest per activation kind and requantisation form, so the per-value
    // work is the requantisation, one clamp and one store.
    if let Some(slow) = fast_requant_plan(g, params, bias) {
        prepare(prepared, params, true);
        if path == Depthwise3x3::QuadRuns && runs_3x3_apply(g, params) {
            dw_3x3_runs(g, params.input_zero_point, input, weights, bias, output, prepared);
        } else {
            let ops = Operands { input, weights, bias, output: &mut *output, scratch: &mut *acc_all };
            // |acc| < 2^30 (checked), so `2 acc` is exact; `FastRequant` includes `zp_out`. With
            // the whole int8 range as the clamp, a pixel is one assembly block (`ssat_pixel`).
            let rq = |a: i32, w: &[u32; 3]| FastRequant::from_words(w).apply(a.wrapping_mul(2));
            with_epilogue!(params, |finish, full| {
                let mode = Mode { ssat_pixel: full };
                dw_impl(g, mult, params, ops, prepared, mode, |a, w| finish(rq(a, w)))
            });
        }
        if !slow.channels().is_empty() {
            with_epilogue!(params, |finish, _full| recompute_slow_channels(
                g, mult, params, input, weights, bias, output, &slow, finish
            ));
        }
        return Ok(());
    }
    prepare(prepared, params, false);
    let zp_out = params.output_zero_point;
    let ops = Operands { input, weights, bias, output, scratch: acc_all };
    let rq = |a: i32, w: &[u32; 3]| PreparedRequant::from_words(w).apply(a).saturating_add(zp_out);
    let mode = Mode { ssat_pixel: false };
    with_epilogue!(params, |finish, _full| dw_impl(g, mult, params, ops, prepared, mode, |a, w| finish(rq(a, w))));
    Ok(())
}

/// The per-channel requantisation table in scratch: the [`FastRequant`] words where `fast`
/// ([`fast_requant_plan`]), else the [`PreparedRequant`] words. A slow channel of a fast call
/// gets its `PreparedRequant` words, which the fast paths read as some `FastRequant` (a
/// placeholder value, recomputed by [`recompute_slow_channels`]).
fn prepare(prepared: &mut [[u32; 3]], params: &ConvI8Params<'_>, fast: bool) {
    for (p, &r) in prepared.iter_mut().zip(params.requant) {
        *p = table_words(r, params.output_zero_point, fast);
    }
}

/// `true` if the layer takes [`dw_3x3_runs`] (given the fast requantisation): a 3x3 kernel
/// with dilation 1, an int8 input zero point (the padding value of the halos), strides up to
/// 48, channel multiplier 1, a multiple of 4 channels, the int8 range as the clamp, no
/// activation table and no position bias.
fn runs_3x3_apply(g: &Conv2dGeometry, params: &ConvI8Params<'_>) -> bool {
    (g.k_h, g.k_w, g.dilation_h, g.dilation_w) == (3, 3, 1, 1)
        && (-128..=127).contains(&params.input_zero_point)
        && g.stride_h <= HALO_BYTES / 16
        && g.stride_w <= HALO_BYTES / 16
        && g.out_c == g.in_c
        && g.out_c.is_multiple_of(4)
        && params.lut.is_none()
        && (params.act_min, params.act_max) == (-128, 127)
        && params.position_bias.is_none()
}

/// Bytes of the stack buffer of [`halo_runs`] (a zero-point padded copy of one quad's input
/// around a border rectangle).
const HALO_BYTES: usize = 768;

/// The outputs `[first, end)` along one axis (stride `s`, padding `pad`, `n_in` inputs) whose
/// 3 taps are all inside the input (possibly empty, `first <= end <= n_out`).
fn inner_range(n_out: usize, s: usize, pad: usize, n_in: usize) -> (usize, usize) {
    // `s >= 1` in a validated geometry; `max(1)` and `max`/`min` instead of `clamp` keep the
    // release build free of panic paths (the localizer's no-panic link check).
    let s = s.max(1);
    let first = pad.div_ceil(s).min(n_out);
    let end = (n_in + pad).checked_sub(3).map_or(0, |v| v / s + 1).max(first).min(n_out);
    (first, end)
}

/// The raw weight words (4 channels) of quad `q` for the 9 taps.
fn quad_taps(weights: &[i8], c: usize, q: usize) -> [[u32; 3]; 3] {
    core::array::from_fn(|ky| {
        core::array::from_fn(|kx| {
            let o = (ky * 3 + kx) * c + 4 * q;
            weights.get(o..o + 4).and_then(|b| <&[i8; 4]>::try_from(b).ok()).map_or(0, load_word)
        })
    })
}

/// A rectangle of output pixels `[y0, y1) x [x0, x1)`.
#[derive(Clone, Copy)]
struct Rect {
    y0: usize,
    y1: usize,
    x0: usize,
    x1: usize,
}

/// Every output pixel of a layer that [`runs_3x3_apply`] to, one quad of channels at a time,
/// with one [`Dw3x3Quad`] per quad (the weights widened and doubled once, the input zero point
/// folded into the initial values `2 (bias - zp sum w)`, an exact identity of the integer sum):
/// the pixels whose window is inside the input as one [`dw3x3_run`] on the input, the border
/// rows and columns by [`halo_runs`] (their padding taps read `zp`, which the folded initial
/// values cancel exactly). `prepared` holds the [`FastRequant`] words.
fn dw_3x3_runs(
    g: &Conv2dGeometry,
    zp: i32,
    input: &[i8],
    weights: &[i8],
    bias: &[i32],
    output: &mut [i8],
    prepared: &[[u32; 3]],
) {
    let c = g.out_c;
    let (t, b) = inner_range(g.out_h, g.stride_h, g.pad_top, g.in_h);
    let (l, r) = inner_range(g.out_w, g.stride_w, g.pad_left, g.in_w);
    let borders = [
        Rect { y0: 0, y1: t, x0: 0, x1: g.out_w },
        Rect { y0: b, y1: g.out_h, x0: 0, x1: g.out_w },
        Rect { y0: t, y1: b, x0: 0, x1: l },
        Rect { y0: t, y1: b, x0: r, x1: g.out_w },
    ];
    let mut halo = [0u32; HALO_BYTES / 4];
    let quads = bias.as_chunks::<4>().0.iter().zip(prepared.as_chunks::<4>().0).take(c / 4);
    for (q, (bq, rq)) in quads.enumerate() {
        let mut frame = Dw3x3Quad::new(&quad_taps(weights, c, q), bq, zp, rq);
        if t < b && l < r {
            let run = Dw3x3Run {
                x0: ((t * g.stride_h - g.pad_top) * g.in_w + l * g.stride_w - g.pad_left) * c + 4 * q,
                o0: (t * g.out_w + l) * c + 4 * q,
                row: g.in_w * c,
                c,
                cols: r - l,
                rows: b - t,
                dx_in: g.stride_w * c,
                dy_in: g.stride_h * g.in_w * c,
                dx_out: c,
                dy_out: g.out_w * c,
            };
            dw3x3_run(input, output, &mut frame, &run);
        }
        for rect in borders {
            halo_runs(g, q, zp as i8, rect, input, output, &mut frame, &mut halo);
        }
    }
}

/// The output pixels of `rect` for quad `q` in chunks whose input windows fit [`HALO_BYTES`]:
/// per chunk the quad's 4 input bytes of every window pixel are copied into `halo` (`zp` for
/// the pixels in the padding) and the chunk is one [`dw3x3_run`] on it.
#[allow(clippy::too_many_arguments)]
fn halo_runs(
    g: &Conv2dGeometry,
    q: usize,
    zp: i8,
    rect: Rect,
    input: &[i8],
    output: &mut [i8],
    frame: &mut Dw3x3Quad,
    halo: &mut [u32; HALO_BYTES / 4],
) {
    // Strides >= 1 in a validated geometry; `max(1)` keeps the divisions free of panic paths.
    let (sh, sw, c) = (g.stride_h.max(1), g.stride_w.max(1), g.out_c);
    let zp_word = u32::from_le_bytes([zp as u8; 4]);
    let words = HALO_BYTES / 4;
    let span = |n: usize, s: usize| n.saturating_sub(1) * s + 3;
    let rows_max = (words / 3 - 3) / sh + 1;
    let mut oy = rect.y0;
    while oy < rect.y1 {
        let rows = (rect.y1 - oy).min(rows_max);
        let hr = span(rows, sh);
        let cols_max = (words / hr - 3) / sw + 1;
        let mut ox = rect.x0;
        while ox < rect.x1 {
            let cols = (rect.x1 - ox).min(cols_max);
            let hc = span(cols, sw);
            let (iy0, ix0) = ((oy * sh) as isize - g.pad_top as isize, (ox * sw) as isize - g.pad_left as isize);
            let valid = |i0: isize, n: usize, len: usize| {
                let lo = (-i0).max(0).min(n as isize) as usize;
                (lo, ((len as isize - i0).max(lo as isize).min(n as isize)) as usize)
            };
            let (ya, yb) = valid(iy0, hr, g.in_h);
            let (xa, xb) = valid(ix0, hc, g.in_w);
            for (y, hrow) in halo.chunks_exact_mut(hc.max(1)).take(hr).enumerate() {
                let inside =
                    hrow.split_at_mut_checked(xa).and_then(|(l, r)| Some((l, r.split_at_mut_checked(xb - xa)?)));
                match inside {
                    Some((left, (mid, right))) if (ya..yb).contains(&y) && xa < xb => {
                        left.fill(zp_word);
                        right.fill(zp_word);
                        // In bounds: `0 <= iy0 + y < in_h`, `0 <= ix0 + xa`.
                        let start = (((iy0 + y as isize) as usize) * g.in_w + (ix0 + xa as isize) as usize) * c + 4 * q;
                        copy_quad_column(input, start, c, mid, zp_word);
                    }
                    _ => hrow.fill(zp_word),
                }
            }
            let halo_bytes: &[i8] = bytemuck::cast_slice(&halo[..]);
            let run = Dw3x3Run {
                x0: 0,
                o0: (oy * g.out_w + ox) * c + 4 * q,
                row: 4 * hc,
                c: 4,
                cols,
                rows,
                dx_in: 4 * sw,
                dy_in: 4 * hc * sh,
                dx_out: c,
                dy_out: g.out_w * c,
            };
            dw3x3_run(halo_bytes, output, frame, &run);
            ox += cols;
        }
        oy += rows;
    }
}

/// Copies the quad's 4 input bytes of `dst.len()` consecutive pixels, starting at byte `start`
/// (a multiple of 4) of the HWC `input` with `c` channels (a multiple of 4), into `dst` as
/// little-endian words. On a word-aligned input (the arena's tensors are 16-byte aligned) one
/// word load and store per pixel; otherwise byte by byte. A pixel past the input (not reached
/// with a validated geometry) reads `zp_word`.
fn copy_quad_column(input: &[i8], start: usize, c: usize, dst: &mut [u32], zp_word: u32) {
    debug_assert!(start.is_multiple_of(4) && c.is_multiple_of(4) && c > 0);
    if let Ok(words) = bytemuck::try_cast_slice::<i8, u32>(input) {
        let (first, stride) = (start / 4, c / 4);
        for (k, d) in dst.iter_mut().enumerate() {
            *d = words.get(first + k * stride).map_or(zp_word, |&w| u32::from_le(w));
        }
        return;
    }
    for (k, d) in dst.iter_mut().enumerate() {
        let bytes = input.get(start + k * c..).and_then(|s| s.first_chunk::<4>());
        *d = bytes.map_or(zp_word, |w| u32::from_le_bytes(w.map(|b| b as u8)));
    }
}

/// How [`dw_impl`] runs: `ssat_pixel`, the requantisation table holds [`FastRequant`] words
/// and the clamp is the int8 range (a whole pixel in assembly).
#[derive(Clone, Copy)]
struct Mode {
    ssat_pixel: bool,
}

/// Most channels of a call that may fail the [`FastRequant`] conditions while the others use it.
const MAX_SLOW_CHANNELS: usize = 8;

/// The channels of a call that cannot use [`FastRequant`] (at most [`MAX_SLOW_CHANNELS`]).
struct SlowChannels {
    list: [usize; MAX_SLOW_CHANNELS],
    len: usize,
}

impl SlowChannels {
    fn channels(&self) -> &[usize] {
        &self.list[..self.len.min(MAX_SLOW_CHANNELS)]
    }
}

/// `Some(slow)` if there is no position bias and all channels but the (at most
/// [`MAX_SLOW_CHANNELS`]) `slow` ones can use [`FastRequant`]: a right shift in its range and
/// `|bias| + taps * 2^15 < 2^30` (`|x - zp| <= 255`, `|w| <= 128`), so the exact accumulator
/// satisfies `|acc| < 2^30`. A channel with a large weight next to small ones (the sample model's
/// blocks 4 and 6: one weight of 158 and 243 before folding) needs a left shift and would
/// otherwise send the whole layer to the general requantisation.
fn fast_requant_plan(g: &Conv2dGeometry, params: &ConvI8Params<'_>, bias: &[i32]) -> Option<SlowChannels> {
    if params.position_bias.is_some() {
        return None;
    }
    let taps = g.k_h.saturating_mul(g.k_w);
    let mut slow = SlowChannels { list: [0; MAX_SLOW_CHANNELS], len: 0 };
    for (o, (&r, &b)) in params.requant.iter().zip(bias).enumerate() {
        if fast_requant_for_channel(r, params.output_zero_point, b, taps).is_some() {
            continue;
        }
        *slow.list.get_mut(slow.len)? = o;
        slow.len += 1;
    }
    Some(slow)
}

/// Recomputes the `slow` channels of every output pixel (the fast paths wrote placeholders for
/// them) as the reference does: `bias + sum over the in-bounds taps of (x - zp) w`, the general
/// requantisation, the output zero point and `finish` (the clamp and table). About 10
/// instructions per tap, for a few channels only.
#[allow(clippy::too_many_arguments)]
fn recompute_slow_channels(
    g: &Conv2dGeometry,
    mult: NonZeroUsize,
    params: &ConvI8Params<'_>,
    input: &[i8],
    weights: &[i8],
    bias: &[i32],
    output: &mut [i8],
    slow: &SlowChannels,
    finish: impl Fn(i32) -> i8,
) {
    let zp = params.input_zero_point;
    for &o in slow.channels() {
        let (Some(&r), Some(&b)) = (params.requant.get(o), bias.get(o)) else { continue };
        let rq = PreparedRequant::new(r);
        let ci = o / mult;
        for oy in 0..g.out_h {
            let (ky0, ky1) = valid_taps(oy, g.stride_h, g.dilation_h, g.pad_top, g.k_h, g.in_h);
            for ox in 0..g.out_w {
                let (kx0, kx1) = valid_taps(ox, g.stride_w, g.dilation_w, g.pad_left, g.k_w, g.in_w);
                let mut acc = b;
                for ky in ky0..ky1 {
                    let iy = oy * g.stride_h + ky * g.dilation_h - g.pad_top;
                    for kx in kx0..kx1 {
                        let ix = ox * g.stride_w + kx * g.dilation_w - g.pad_left;
                        let x = input.get((iy * g.in_w + ix) * g.in_c + ci).map_or(zp, |&v| i32::from(v));
                        let w = weights.get((ky * g.k_w + kx) * g.out_c + o).map_or(0, |&v| i32::from(v));
                        acc = acc.wrapping_add((x - zp) * w);
                    }
                }
                if let Some(y) = output.get_mut((oy * g.out_w + ox) * g.out_c + o) {
                    *y = finish(rq.apply(acc).saturating_add(params.output_zero_point));
                }
            }
        }
    }
}

/// `mult`: the channel multiplier `out_c / groups`; `ops.scratch`: the accumulator words
/// (`out_c`); `prepared`: the requantisation table ([`prepare`]).
#[inline(always)]
fn dw_impl(
    g: &Conv2dGeometry,
    mult: NonZeroUsize,
    params: &ConvI8Params<'_>,
    ops: Operands<'_>,
    prepared: &[[u32; 3]],
    mode: Mode,
    finish: impl Fn(i32, &[u32; 3]) -> i8,
) {
    let Operands { input, weights, bias, output, scratch: acc_all } = ops;
    let Mode { ssat_pixel } = mode;
    let c_all = g.out_c;
    let c_in = g.in_c;
    let zp = params.input_zero_point;
    let zp_pair = pack_i16x2(zp as i16, zp as i16);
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
    use std::vec;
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
        assert!(fast_requant_plan(g, &params, &bias).is_some_and(|s| s.channels().is_empty()));
        assert_int8_matches_reference(g, &params, &input, &weights, &bias);
    }

    /// The interior 3x3 path on the model's shapes (16 to 64 channels, stride 1 and 2, padding
    /// 0 and 1, odd and even sizes): it applies, and optimised == reference.
    #[test]
    fn interior_3x3_bit_exact() {
        for (i, &(h, w, c, stride, pad)) in
            [(8, 10, 16, 1, 1), (9, 7, 32, 2, 1), (6, 6, 64, 1, 0), (5, 11, 4, 2, 0), (3, 3, 8, 1, 0)]
                .iter()
                .enumerate()
        {
            let g = Conv2dGeometry::simple(h, w, c, c, 3, stride, pad).with_groups(c);
            let rq = [Requant { multiplier: 1 << 30, shift: -3 }; 1];
            assert!(runs_3x3_apply(&g, &plain_i8_params(&rq)));
            case(&g, 17 + i as u64, 0);
        }
    }

    /// The halo copy's word path (aligned input) and byte path (unaligned) give the same words,
    /// `zp` for pixels past the input.
    #[test]
    fn quad_column_copy_paths_agree() {
        let words: Vec<u32> = (0..64u32).map(|i| i.wrapping_mul(0x9E37_79B9)).collect();
        let aligned: &[i8] = bytemuck::cast_slice(&words);
        let mut buf = vec![0i8; aligned.len() + 2];
        let off = if (buf.as_ptr() as usize + 1).is_multiple_of(4) { 2 } else { 1 };
        buf[off..off + aligned.len()].copy_from_slice(aligned);
        let unaligned = &buf[off..off + aligned.len()];
        assert!(bytemuck::try_cast_slice::<i8, u32>(unaligned).is_err());
        let zp = 0x8181_8181;
        for (start, c, n) in [(0, 4, 5), (8, 16, 4), (12, 32, 8), (200, 8, 10)] {
            let want: Vec<u32> = (0..n)
                .map(|k| {
                    let b = aligned.get(start + k * c..).and_then(|s| s.first_chunk::<4>());
                    b.map_or(zp, |w| u32::from_le_bytes(w.map(|b| b as u8)))
                })
                .collect();
            for input in [aligned, unaligned] {
                let mut got = vec![0u32; n];
                copy_quad_column(input, start, c, &mut got, zp);
                assert_eq!(got, want, "start {start}, c {c}");
            }
        }
    }

    #[test]
    fn slow_channels_listed_up_to_the_limit() {
        let g = Conv2dGeometry::simple(3, 3, 4, 4, 3, 1, 1).with_groups(4);
        let rq = [Requant { multiplier: 1 << 30, shift: -3 }; 4];
        let p = plain_i8_params(&rq);
        let slow = |p: &ConvI8Params<'_>, bias: &[i32]| fast_requant_plan(&g, p, bias).map(|s| s.channels().to_vec());
        assert_eq!(slow(&p, &[0; 4]), Some(vec![]));
        assert_eq!(slow(&p, &[0, 1 << 30, 0, 0]), Some(vec![1]));
        let rq0 = [Requant { multiplier: 1 << 30, shift: 0 }; 4];
        assert_eq!(slow(&ConvI8Params { requant: &rq0, ..p }, &[0; 4]), Some(vec![0, 1, 2, 3]));
        let pb = [0i32; 36];
        assert_eq!(slow(&ConvI8Params { position_bias: Some(&pb), ..p }, &[0; 4]), None);
        let g12 = Conv2dGeometry::simple(3, 3, 12, 12, 3, 1, 1).with_groups(12);
        let rq12 = [Requant { multiplier: 1 << 30, shift: 1 }; 12];
        let p12 = ConvI8Params { requant: &rq12, ..p };
        assert!(fast_requant_plan(&g12, &p12, &[0; 12]).is_none(), "12 slow channels > {MAX_SLOW_CHANNELS}");
    }

    /// A few channels that need the general requantisation (shift 0, a left shift, a bias too
    /// large for the fast form) among fast ones, on the interior path, the tap-table path, a
    /// channel multiplier of 2 and with a clamp and a LUT: optimised == reference.
    #[test]
    fn slow_channels_bit_exact() {
        let lut: [i8; 256] = core::array::from_fn(|i| (i as u8).wrapping_mul(91) as i8);
        let shapes = [(8, 10, 16, 1, 1, 1), (9, 7, 32, 2, 1, 1), (5, 6, 6, 1, 1, 2)];
        for (i, &(h, w, c, stride, pad, mult)) in shapes.iter().enumerate() {
            let g = Conv2dGeometry::simple(h, w, c, c * mult, 3, stride, pad).with_groups(c);
            let mut rng = Xorshift::new(40 + i as u64);
            let input = rng.bytes(g.input_len());
            let weights = rng.bytes(g.weight_len());
            let mut bias: Vec<i32> = (0..g.out_c).map(|_| i32::from(rng.byte()) * 1021).collect();
            bias[2] = 1 << 30;
            let requant: Vec<Requant> = (0..g.out_c)
                .map(|o| match o {
                    3 => Requant { multiplier: 1_518_500_250, shift: 0 },
                    5 => Requant { multiplier: 1_100_000_000, shift: 1 },
                    _ => Requant { multiplier: (1 << 30) + (o as i32) * 7_001_537, shift: -7 - (o as i32 % 5) },
                })
                .collect();
            for act in 0..3u8 {
                let params = ConvI8Params {
                    input_zero_point: -3,
                    output_zero_point: 5,
                    requant: &requant,
                    act_min: if act == 0 { -128 } else { -20 },
                    act_max: if act == 0 { 127 } else { 90 },
                    lut: (act == 2).then_some(&lut),
                    position_bias: None,
                };
                let slow = fast_requant_plan(&g, &params, &bias).map(|s| s.channels().to_vec());
                assert_eq!(slow, Some(vec![2, 3, 5]));
                assert_int8_matches_reference(&g, &params, &input, &weights, &bias);
            }
        }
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
