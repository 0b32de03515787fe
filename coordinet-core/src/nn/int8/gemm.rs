//! The general int8 convolution (dense and grouped, any window): im2col blocks and the 16-bit dual MAC.
//!
//! Bit-exact with [`crate::nn::reference::conv2d_i8`] (same integer sum, same requantisation).
//!
//! ## Algorithm
//!
//! 1. Once per call and chunk of up to [`WEIGHT_CHUNK_WORDS`](super::blocking::WEIGHT_CHUNK_WORDS)` / (2 ceil(K/4))` output channels
//!    (`K = k_h k_w in_c / groups`, normally all channels of a group): each weight row (OHWI,
//!    contiguous) is expanded to 16 bits for `SMLAD`: word `g` of the row, `[w0, w1, w2, w3]`
//!    = weights `4g..4g+4` (the last one zero-padded), becomes the pair `SXTB16(w) = (w0, w2)`,
//!    `SXTB16(w, ROR 8) = (w1, w3)`. The input zero point is folded into a per-channel effective
//!    bias `bias[o] - zp * sum(w[o])`, the sum taken from the expanded pairs (two `SMLAD` against
//!    `(1, 1)` per word; a separate pass where the raw rows are read instead).
//! 2. Output pixels in blocks of [`PIXELS_PER_BLOCK`](super::blocking::PIXELS_PER_BLOCK) (4): the block's input windows are copied
//!    once per chunk into an im2col buffer of sign-extended 16-bit values, *raw* (padding = the
//!    input zero point, so it cancels against the effective bias exactly), in the same order:
//!    for reduction group `g` and pixel `j`, words `(x0, x2)` and `(x1, x3)` at `(g * 4 + j) * 2`.
//!    This costs about one instruction per value when `in_c / groups` is a multiple of 4 (word
//!    copy + 2 `SXTB16`) and is amortised over all channels of the chunk; other channel counts (the
//!    first layer's 3) gather the pixel's reduction vector raw into a stack buffer first (about a
//!    byte copy per value), and only reductions longer than 160 values use a per-value insert.
//!    An unpadded 1x1 convolution (the fast 1x1 path) copies one input pixel per output pixel
//!    with no tap arithmetic.
//! 3. Per output channel: [`crate::nn::dsp::dot_groups`] (assembly on the DSP targets): per 4
//!    reduction steps and 4 pixels (16 MACs) 1 `LDRD` (weights), 2 `LDM` (inputs), 8 `SMLAD`,
//!    unrolled 4 times: 46 instructions per 64 MACs (0.72 per MAC); then requantisation of the
//!    4 accumulators, in the short [`FastRequant`] form when every channel allows it and there is
//!    no position bias (`fast_requant_applies`), else as [`PreparedRequant`]. On x86-64 the
//!    reduction is SSE2 `PMADDWD` (`dsp::sse2`). When the expanded weights of a group need
//!    more than one chunk of fewer than [`RAW_ROWS_BELOW_CHUNK`] channels (a long reduction:
//!    `K = 11,520` for a 3x3 convolution over 1280 channels gives chunks of one channel), the
//!    raw weight rows are read instead ([`crate::nn::dsp::dot_groups_raw`], sign extension in
//!    registers: 54 instructions per 64 MACs on the DSP targets), so that the im2col block is
//!    built once per pixel block and group rather than once per chunk (same scratch formula).
//!
//! One-group convolutions without a position bias whose channels all take [`FastRequant`]
//! (and that do not read raw rows) skip steps 1-3 for the pointwise kernel's block loop over this
//! kernel's im2col (`pointwise::fast_blocks`): doubled weights and the whole channel loop of a
//! block in one assembly block, requantisation included. On the Cortex-M7 that took the
//! first layer (3 channels) from 3.19 to 2.63 instructions per MAC and the 3x3 benchmark from
//! 0.925 to 0.884.

use super::blocking::{COLS, N, chunk_channels};
use super::epilogue::with_epilogue;
use super::{Operands, pointwise};
use crate::nn::conv_params::ConvI8Params;
use crate::nn::dsp::{
    RAW_ROWS_BELOW_CHUNK, USES_DSP_ASM, dot_groups, dot_groups_raw, load_word, pack_i16x2, row_words, smlad, sxtb16,
    sxtb16_ror8,
};
use crate::nn::requant::{FastRequant, PreparedRequant, fast_requant_for_channel, table_words};
use crate::nn::rows::row_pairs;
use crate::nn::shape::{Conv2dGeometry, ShapeError, valid_taps};
use core::num::NonZeroUsize;

/// Scratch words of [`gemm_conv`]: effective biases and prepared multipliers (`4 * out_c`),
/// expanded weights and accumulators per chunk, one im2col block.
pub(super) fn scratch_words(g: &Conv2dGeometry) -> usize {
    let groups4 = g.reduction_len().div_ceil(4);
    4 * g.out_c + (2 * groups4 + N) * chunk_channels(g) + groups4 * COLS
}

/// The sum of a raw weight row. On the DSP targets per word 2 `SXTB16` and 2 `SMLAD` against
/// `(1, 1)` (1.25 instructions per weight; the byte loop LLVM makes of the iterator sum takes 4,
/// and with the raw rows of a 3x3 convolution over 1280 channels on 3x5 pixels this pass was a
/// fifth of the layer); elsewhere the iterator sum, which vectorises.
fn row_sum(row: &[i8]) -> i32 {
    if !USES_DSP_ASM {
        return row.iter().map(|&w| i32::from(w)).sum();
    }
    let ones = pack_i16x2(1, 1);
    let add = |s: i32, x: u32| smlad(sxtb16_ror8(x), ones, smlad(sxtb16(x), ones, s));
    let (w4, last) = row_words(row);
    last.into_iter().fold(w4.iter().map(load_word).fold(0i32, add), add)
}

/// Writes the 16-bit value `v` of reduction index `k`, pixel `j` into the im2col block.
#[inline(always)]
fn put_half(cols: &mut [[u32; COLS]], k: usize, j: usize, v: i32) {
    let r = k % 4;
    if let Some(word) = cols.get_mut(k / 4).and_then(|c| c.get_mut(2 * j + (r & 1))) {
        let sh = 16 * (r >> 1);
        *word = (*word & !(0xffff << sh)) | (u32::from(v as i16 as u16) << sh);
    }
}

/// Copies a run of input values (a multiple of 4) into pixel column `j` of consecutive groups.
#[inline(always)]
fn copy_run(px: &[i8], dst: &mut [[u32; COLS]], j: usize) {
    if j >= N {
        return;
    }
    // Two groups per iteration (the copy is ~1 instruction per value).
    let (x8, x_rest) = px.as_chunks::<8>();
    let (d2, d_rest) = dst.as_chunks_mut::<2>();
    for (d, x) in d2.iter_mut().zip(x8) {
        let (a, b) = x.split_at(4);
        let (a, b) = (load_word(a.try_into().unwrap_or(&[0; 4])), load_word(b.try_into().unwrap_or(&[0; 4])));
        d[0][2 * j] = sxtb16(a);
        d[0][2 * j + 1] = sxtb16_ror8(a);
        d[1][2 * j] = sxtb16(b);
        d[1][2 * j + 1] = sxtb16_ror8(b);
    }
    let done = x8.len().min(d2.len());
    let rest_dst = if done == d2.len() { d_rest } else { &mut [] };
    let rest_src = if done == x8.len() { x_rest } else { &[] };
    for (c, x4) in rest_dst.iter_mut().zip(rest_src.as_chunks::<4>().0) {
        let x = load_word(x4);
        c[2 * j] = sxtb16(x);
        c[2 * j + 1] = sxtb16_ror8(x);
    }
}

/// Fills the im2col block for the pixels `start .. start + n` (n <= 4) of group `grp`.
/// `out_w`: the output width; `gather`: [`gather_column`]'s buffer, filled with the input zero
/// point once per call of [`gemm_conv`].
#[allow(clippy::too_many_arguments)]
fn im2col(
    g: &Conv2dGeometry,
    out_w: NonZeroUsize,
    zp: i32,
    input: &[i8],
    grp: usize,
    start: usize,
    n: usize,
    gather: &mut [i8; GATHER_MAX],
    cols: &mut [[u32; COLS]],
) {
    // A block has at most `N` pixels (this bounds the column index `2 j + 1 < COLS`).
    let n = n.min(N);
    let ipg = g.in_per_group();
    let zp_pair = pack_i16x2(zp as i16, zp as i16);
    let fast = ipg.is_multiple_of(4);
    let unpadded_1x1 =
        fast && g.k_h == 1 && g.k_w == 1 && g.pad_top == 0 && g.pad_left == 0 && g.pad_bottom == 0 && g.pad_right == 0;
    // With one group and dense columns, the k_w taps of a kernel row are one contiguous run of
    // k_w * in_c values in both the input and the reduction order.
    let row_runs = fast && g.groups == 1 && g.dilation_w == 1;
    for j in 0..n {
        let p = start + j;
        let (oy, ox) = (p / out_w, p % out_w);
        if unpadded_1x1 {
            // Fast 1x1 path: the window is one input pixel, always inside the input.
            let src = (oy * g.stride_h * g.in_w + ox * g.stride_w) * g.in_c + grp * ipg;
            copy_run(input.get(src..src + ipg).unwrap_or(&[]), cols, j);
            continue;
        }
        let (ky0, ky1) = valid_taps(oy, g.stride_h, g.dilation_h, g.pad_top, g.k_h, g.in_h);
        let (kx0, kx1) = valid_taps(ox, g.stride_w, g.dilation_w, g.pad_left, g.k_w, g.in_w);
        if !fast && gather_column(g, zp, input, grp, (oy, ox), (ky0, ky1), (kx0, kx1), gather, cols, j) {
            continue;
        }
        for ky in 0..g.k_h {
            let row_inside = ky >= ky0 && ky < ky1;
            if row_runs && row_inside && kx0 == 0 && kx1 == g.k_w {
                let iy = oy * g.stride_h + ky * g.dilation_h - g.pad_top;
                let ix = ox * g.stride_w - g.pad_left;
                let src = (iy * g.in_w + ix) * g.in_c;
                let len = g.k_w * g.in_c;
                let k0 = ky * g.k_w * ipg;
                let dst = cols.get_mut(k0 / 4..(k0 + len) / 4).unwrap_or(&mut []);
                copy_run(input.get(src..src + len).unwrap_or(&[]), dst, j);
                continue;
            }
            for kx in 0..g.k_w {
                let k0 = (ky * g.k_w + kx) * ipg;
                let inside = row_inside && kx >= kx0 && kx < kx1;
                let px = if inside {
                    let iy = oy * g.stride_h + ky * g.dilation_h - g.pad_top;
                    let ix = ox * g.stride_w + kx * g.dilation_w - g.pad_left;
                    let src = (iy * g.in_w + ix) * g.in_c + grp * ipg;
                    input.get(src..src + ipg)
                } else {
                    None
                };
                if fast {
                    let dst = cols.get_mut(k0 / 4..k0 / 4 + ipg / 4).unwrap_or(&mut []);
                    match px {
                        Some(px) => copy_run(px, dst, j),
                        None => {
                            for c in dst.iter_mut() {
                                c[2 * j] = zp_pair;
                                c[2 * j + 1] = zp_pair;
                            }
                        }
                    }
                } else {
                    for i in 0..ipg {
                        let v = px.and_then(|s| s.get(i)).map_or(zp, |&x| i32::from(x));
                        put_half(cols, k0 + i, j, v);
                    }
                }
            }
        }
    }
}

/// Most reduction values [`gather_column`] takes (a multiple of 4; ResNet's first layer, 7x7 x 3
/// channels = 147 values, fits).
const GATHER_MAX: usize = 160;

/// Pixel column `j` of the im2col block when `in_per_group` is not a multiple of 4 (e.g. the first
/// layer's 3 channels): the pixel's whole reduction vector (tap-major, padding = the input zero
/// point) is gathered raw into a stack buffer, one byte run per kernel row when the taps of a row
/// are contiguous (one group, dilation 1) and per tap otherwise, then widened by [`copy_run`]:
/// the same words the per-value [`put_half`] writes, at about a byte copy per value. `false`
/// (nothing written) when the reduction is longer than [`GATHER_MAX`].
///
/// `buf` is the caller's, filled with the input zero point once per call: a pixel with every tap
/// inside the input overwrites all `K` values, a border pixel first resets them to the zero
/// point, and the padding up to the last group of 4 is never written.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn gather_column(
    g: &Conv2dGeometry,
    zp: i32,
    input: &[i8],
    grp: usize,
    (oy, ox): (usize, usize),
    (ky0, ky1): (usize, usize),
    (kx0, kx1): (usize, usize),
    buf: &mut [i8; GATHER_MAX],
    cols: &mut [[u32; COLS]],
    j: usize,
) -> bool {
    let ipg = g.in_per_group();
    let k_len = g.reduction_len();
    if k_len > GATHER_MAX {
        return false;
    }
    if (ky0, ky1, kx0, kx1) != (0, g.k_h, 0, g.k_w) {
        for v in buf.iter_mut().take(k_len) {
            *v = zp as i8;
        }
    }
    let contiguous = g.groups == 1 && g.dilation_w == 1;
    // No run at all when no tap of a row is inside the input (`kx0 == kx1`).
    let n_kx = kx1 - kx0;
    let (taps_per_run, runs) = if contiguous { (n_kx, usize::from(n_kx > 0)) } else { (1, n_kx) };
    let len = taps_per_run * ipg;
    for ky in ky0..ky1 {
        let iy = oy * g.stride_h + ky * g.dilation_h - g.pad_top;
        for r in 0..runs {
            let kx = kx0 + r;
            let ix = ox * g.stride_w + kx * g.dilation_w - g.pad_left;
            let src = (iy * g.in_w + ix) * g.in_c + grp * ipg;
            let k0 = (ky * g.k_w + kx) * ipg;
            if let (Some(s), Some(d)) = (input.get(src..src + len), buf.get_mut(k0..k0 + len)) {
                for (d, &s) in d.iter_mut().zip(s) {
                    *d = s;
                }
            }
        }
    }
    let groups = k_len.div_ceil(4);
    copy_run(buf.get(..4 * groups).unwrap_or(&[]), cols.get_mut(..groups).unwrap_or(&mut []), j);
    true
}

/// Requantises the accumulators of channels `c0 .. c0 + accs.len()` for the block's pixels
/// `start .. start + n` into the (contiguous) output rows. Out of line so that it gets its own
/// registers; specialised per activation kind.
/// `fast`: `prepared` holds [`FastRequant`] words (which include the output zero point), else
/// [`PreparedRequant`] words.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn write_block(
    params: &ConvI8Params<'_>,
    fast: bool,
    prepared: &[[u32; 3]],
    accs: &[[u32; N]],
    output: &mut [i8],
    out_c: usize,
    start: usize,
    n: usize,
    c0: usize,
) {
    let zp = params.output_zero_point;
    let at = (out_c, start, n, c0);
    if fast {
        // |acc| < 2^30 (`fast_requant_applies`), so `2 acc` is exact.
        let rq = |w: &[u32; 3], a: i32| FastRequant::from_words(w).apply(a.wrapping_mul(2));
        with_epilogue!(params, |finish, _full| store(prepared, accs, output, at, rq, finish))
    } else {
        let rq = |w: &[u32; 3], a: i32| PreparedRequant::from_words(w).apply(a).saturating_add(zp);
        with_epilogue!(params, |finish, _full| store(prepared, accs, output, at, rq, finish))
    }
}

/// `true` if every channel can use [`FastRequant`] in [`gemm_conv`]: no position bias and
/// [`fast_requant_for_channel`] over the reduction length `K`.
fn fast_requant_applies(g: &Conv2dGeometry, params: &ConvI8Params<'_>, bias: &[i32]) -> bool {
    let k = g.reduction_len();
    params.position_bias.is_none()
        && params
            .requant
            .iter()
            .zip(bias)
            .all(|(&r, &b)| fast_requant_for_channel(r, params.output_zero_point, b, k).is_some())
}

/// `at = (out_c, start, n, c0)`: the output row length, the block's first pixel and pixel count,
/// and the first channel.
#[inline(always)]
fn store(
    prepared: &[[u32; 3]],
    accs: &[[u32; N]],
    output: &mut [i8],
    (out_c, start, n, c0): (usize, usize, usize, usize),
    rq: impl Fn(&[u32; 3], i32) -> i32,
    f: impl Fn(i32) -> i8,
) {
    let first = start * out_c + c0;
    let len = accs.len();
    if n == N {
        // Full block: the 4 output rows as disjoint slices, one multiplier per channel.
        let rows = output.get_mut(first..).and_then(|t| {
            let (r0, t) = t.split_at_mut_checked(out_c)?;
            let (r1, t) = t.split_at_mut_checked(out_c)?;
            let (r2, r3) = t.split_at_mut_checked(out_c)?;
            Some((r0.get_mut(..len)?, r1.get_mut(..len)?, r2.get_mut(..len)?, r3.get_mut(..len)?))
        });
        if let Some((r0, r1, r2, r3)) = rows {
            let outs = r0.iter_mut().zip(r1.iter_mut()).zip(r2.iter_mut()).zip(r3.iter_mut());
            for ((((y0, y1), y2), y3), (a, w)) in outs.zip(accs.iter().zip(prepared)) {
                *y0 = f(rq(w, a[0] as i32));
                *y1 = f(rq(w, a[1] as i32));
                *y2 = f(rq(w, a[2] as i32));
                *y3 = f(rq(w, a[3] as i32));
            }
            return;
        }
    }
    for j in 0..n.min(N) {
        let base = (start + j) * out_c + c0;
        let Some(row) = output.get_mut(base..base + accs.len()) else { return };
        for ((y, a), w) in row.iter_mut().zip(accs).zip(prepared) {
            *y = f(rq(w, a[j] as i32));
        }
    }
}

/// Where the expanded weights of a group would need several small chunks, the general kernel
/// reads the raw rows instead (`RAW_ROWS_BELOW_CHUNK`): the im2col block is then built once per
/// pixel block and group instead of once per chunk, and the expanded-weight scratch holds
/// accumulators for more channels. The scratch formula is unchanged (it is part of the blob's
/// memory plan, computed on the host and checked on the device).
fn reads_raw_rows(g: &Conv2dGeometry) -> bool {
    let chunk = chunk_channels(g);
    chunk < g.out_per_group() && chunk < RAW_ROWS_BELOW_CHUNK
}

/// One group without a position bias, every channel on `FastRequant`, no raw rows: the
/// pointwise kernel's block loop (the channel loop with requantisation in assembly) over this
/// kernel's im2col. `false` (output untouched) where that does not apply; the dispatcher then
/// calls [`gemm_conv`]. Kept out of [`gemm_conv`] so that its code generation is unchanged.
pub(super) fn gemm_fast_blocks(g: &Conv2dGeometry, params: &ConvI8Params<'_>, ops: &mut Operands<'_>) -> bool {
    let Some(out_w) = NonZeroUsize::new(g.out_w) else { return false };
    if reads_raw_rows(g) {
        return false;
    }
    let zp = params.input_zero_point;
    let mut gather = [zp as i8; GATHER_MAX];
    pointwise::fast_blocks(g, params, ops, |input, cols, start, n| {
        im2col(g, out_w, zp, input, 0, start, n, &mut gather, cols);
    })
}

/// The general kernel; geometry, lengths and scratch size checked by the caller (the dispatcher).
/// `Err` only for a geometry the validation rejects (a zero reduction length or output width).
pub(super) fn gemm_conv(g: &Conv2dGeometry, params: &ConvI8Params<'_>, ops: Operands<'_>) -> Result<(), ShapeError> {
    let Operands { input, weights, bias, output, scratch } = ops;
    let dims = (NonZeroUsize::new(g.reduction_len()), NonZeroUsize::new(g.out_w));
    let (Some(k_nz), Some(out_w)) = dims else { return Err(ShapeError::ZeroDimension) };
    let k = k_nz.get();
    let zp = params.input_zero_point;
    let chunk = chunk_channels(g);
    let opg = g.out_per_group();
    let raw = reads_raw_rows(g);
    // `k >= 1`, so `ceil(k / 4) >= 1`.
    let groups4_nz = NonZeroUsize::new(k.div_ceil(4)).ok_or(ShapeError::ZeroDimension)?;
    let groups4 = groups4_nz.get();
    let (eff_bias, rest) = scratch.split_at_mut(g.out_c.min(scratch.len()));
    let (prepared, rest) = rest.split_at_mut((3 * g.out_c).min(rest.len()));
    let prepared = prepared.as_chunks_mut::<3>().0;
    let fast = fast_requant_applies(g, params, bias);
    for (p, &r) in prepared.iter_mut().zip(params.requant) {
        *p = table_words(r, params.output_zero_point, fast);
    }
    let cols_words = groups4 * COLS;
    let (wexp_words, acc_words) =
        if raw { (0, rest.len().saturating_sub(cols_words)) } else { (2 * groups4 * chunk, N * chunk) };
    let (wexp, rest) = rest.split_at_mut(wexp_words.min(rest.len()));
    let (acc_buf, cols) = rest.split_at_mut(acc_words.min(rest.len()));
    let chunk = if raw { (acc_buf.len() / N).min(opg).max(1) } else { chunk };
    let acc_buf = acc_buf.as_chunks_mut::<N>().0;
    let wexp = wexp.as_chunks_mut::<2>().0;
    let cols = cols.as_chunks_mut::<COLS>().0;
    // Effective bias: bias - zp * sum(w) (wrapping, like the accumulation itself); where the
    // weights are expanded, the sums come from the expansion (below).
    if raw {
        for ((e, &b), row) in eff_bias.iter_mut().zip(bias).zip(weights.chunks_exact(k)) {
            *e = b.wrapping_sub(zp.wrapping_mul(row_sum(row))) as u32;
        }
    }
    let npix = g.out_h * g.out_w;
    let mut gather = [zp as i8; GATHER_MAX];
    for grp in 0..g.groups {
        let mut c0 = grp * opg;
        let group_end = c0 + opg;
        while c0 < group_end {
            let c1 = (c0 + chunk).min(group_end);
            let rows = weights.get(c0 * k..c1 * k).unwrap_or(&[]);
            if !raw {
                let ebs = eff_bias.get_mut(c0..c1).unwrap_or(&mut []).iter_mut().zip(bias.get(c0..c1).unwrap_or(&[]));
                for ((dst, row), (e, &b)) in row_pairs(&mut *wexp, groups4_nz, rows, k_nz).zip(ebs) {
                    let s = pointwise::expand_row::<false>(row, dst);
                    *e = b.wrapping_sub(zp.wrapping_mul(s)) as u32;
                }
            }
            let ebs = eff_bias.get(c0..c1).unwrap_or(&[]);
            let rqs = prepared.get(c0..c1).unwrap_or(&[]);
            let mut start = 0;
            while start < npix {
                let n = N.min(npix - start);
                im2col(g, out_w, zp, input, grp, start, n, &mut gather, cols);
                if raw {
                    let rows = rows.chunks_exact(k);
                    for (i, ((row, &eb), acc_out)) in rows.zip(ebs).zip(acc_buf.iter_mut()).enumerate() {
                        let mut acc = [eb as i32; N];
                        if let Some(pb) = params.position_bias {
                            for (j, a) in acc.iter_mut().enumerate().take(n) {
                                *a = a.wrapping_add(pb.get((start + j) * g.out_c + c0 + i).copied().unwrap_or(0));
                            }
                        }
                        dot_groups_raw(row, cols, &mut acc);
                        *acc_out = acc.map(|a| a as u32);
                    }
                } else {
                    for (i, ((wrow, &eb), acc_out)) in
                        wexp.chunks_exact(groups4).zip(ebs).zip(acc_buf.iter_mut()).enumerate()
                    {
                        let mut acc = [eb as i32; N];
                        if let Some(pb) = params.position_bias {
                            for (j, a) in acc.iter_mut().enumerate().take(n) {
                                *a = a.wrapping_add(pb.get((start + j) * g.out_c + c0 + i).copied().unwrap_or(0));
                            }
                        }
                        dot_groups(wrow, cols, &mut acc);
                        *acc_out = acc.map(|a| a as u32);
                    }
                }
                let accs = acc_buf.get(..c1 - c0).unwrap_or(&[]);
                write_block(params, fast, rqs, accs, output, g.out_c, start, n, c0);
                start += n;
            }
            c0 = c1;
        }
    }
    Ok(())
}
