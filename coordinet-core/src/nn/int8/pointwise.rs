//! Dedicated int8 pointwise (1x1) convolution with a short requantisation sequence; its block
//! loop (`fast_blocks`) also serves the general kernel's one-group convolutions over their im2col.
//!
//! Bit-exact with [`crate::nn::reference::conv2d_i8`]; [`crate::nn::conv2d_i8`] calls this
//! kernel first and falls back to the general GEMM path (module `gemm`) when it declines.
//!
//! ## When it applies (`handles` + the per-call checks of `conv1x1_i8`)
//!
//! `k_h = k_w = 1`, one group, no padding, `in_c` a multiple of 4 below `2^14` (any stride), no
//! `position_bias`, and for every output channel a right shift `e = -shift` in
//! `1..=`[`MAX_RIGHT_SHIFT`](crate::nn::requant::MAX_RIGHT_SHIFT) and `|bias| + 2^15 in_c < 2^30`.
//! As `|w| <= 128` and `|x - zp_in| <= 255`, the exact accumulator then satisfies `|acc| < 2^30`.
//! Typical conv
//! multipliers (`2^-23 <= m < 0.5`) and biases meet this; anything else takes the general path.
//!
//! ## Algorithm
//!
//! 1. Per call and output channel: the [`FastRequant`] constants (a 4-word table entry
//!    `[2 eff_bias, m, addend, e]`). Per chunk of channels (as the general path, at most
//!    [`WEIGHT_CHUNK_WORDS`](super::blocking::WEIGHT_CHUNK_WORDS) words): the weights expanded to 16-bit `SMLAD`
//!    pairs *doubled* (`SADD16`; `2 w` still fits 16 bits), so the accumulators hold `2 acc`
//!    exactly; the row sums come from the same pass (`SMLAD` with `(1, 1)`), giving the doubled
//!    effective bias `2 (bias - zp_in sum(w))`.
//! 2. Per block of 4 output pixels: the 4 input pixels are sign-extended into the im2col block
//!    ([`crate::nn::dsp::widen_column`], 1.25 instructions per value, amortised over all
//!    channels of the chunk); then the whole channel loop is one assembly block
//!    ([`crate::nn::dsp::pointwise_block`]): per channel the reduction of
//!    [`crate::nn::dsp::dot_groups`] (0.72 instructions per MAC), 4 x 4 instructions of
//!    requantisation + `SSAT`, 4 stores and the loop state. Other clamps / a LUT are a post-pass
//!    over the block (clamping the int8-saturated value is the same, as `[act_min, act_max]`
//!    lies inside the int8 range). The last `npix % 4` pixels take a Rust loop.
//! 3. Requantisation: [`FastRequant::apply`] (`SMMLAR` + shift, 4 instructions instead of ~20;
//!    why it is exact is on [`FastRequant`]).
//!
//! Scratch: `4 * out_c + 2 * (in_c / 4) * chunk + 8 * (in_c / 4)` words (`scratch_words`),
//! never more than [`crate::nn::conv2d_i8_scratch_words`] (which stays the single source of truth).

use super::Operands;
use super::blocking::{COLS, N, chunk_channels};
use super::epilogue::with_epilogue;
use crate::nn::conv_params::ConvI8Params;
use crate::nn::dsp::{
    dot_groups_from, expand_weight_word, load_word, pointwise_block, row_words, sadd16, smlad, widen_column,
};
use crate::nn::requant::{FastRequant, fast_requant_for_channel};
use crate::nn::rows::row_pairs;
use crate::nn::shape::Conv2dGeometry;
use core::num::NonZeroUsize;

/// `true` if the geometry has the pointwise shape [`conv1x1_i8`] takes (the per-channel
/// conditions are checked per call).
pub(super) fn handles(g: &Conv2dGeometry) -> bool {
    g.k_h == 1
        && g.k_w == 1
        && g.groups == 1
        && g.pad_top == 0
        && g.pad_left == 0
        && g.pad_bottom == 0
        && g.pad_right == 0
        && g.in_c > 0
        && g.in_c.is_multiple_of(4)
}

/// Scratch words [`conv1x1_i8`] and [`fast_blocks`] use (`<=`
/// [`crate::nn::conv2d_i8_scratch_words`]).
pub(super) fn scratch_words(g: &Conv2dGeometry) -> usize {
    let groups4 = g.reduction_len().div_ceil(4);
    4 * g.out_c + 2 * groups4 * chunk_channels(g) + groups4 * COLS
}

/// The pointwise kernel; geometry and slice lengths checked by the caller. Returns `false`
/// (output untouched) if this geometry or quantisation is not one it takes (module docs).
pub(super) fn conv1x1_i8(g: &Conv2dGeometry, params: &ConvI8Params<'_>, ops: &mut Operands<'_>) -> bool {
    if !handles(g) {
        return false;
    }
    let Some(out_w) = NonZeroUsize::new(g.out_w) else { return false };
    let k = g.in_c;
    fast_blocks(g, params, ops, |input, cols, start, n| {
        for j in 0..n {
            let p = start + j;
            let (oy, ox) = (p / out_w, p % out_w);
            let src = (oy * g.stride_h * g.in_w + ox * g.stride_w) * k;
            widen_column(input.get(src..src + k).unwrap_or(&[]), cols, j);
        }
    })
}

/// The block loop of the pointwise kernel for any one-group convolution whose im2col block
/// `fill(input, cols, start, n)` builds (the `n <= 4` pixels from `start`, raw values, padding =
/// the input zero point): doubled expanded weights, the whole channel loop of a full block in
/// assembly ([`crate::nn::dsp::pointwise_block`]) and [`FastRequant`] for every channel. The
/// general kernel (module `gemm`) sends it the one-group convolutions without a position bias
/// whose channels all take `FastRequant` (the first layer's 3 channels, dense 3x3), so that the
/// per-channel loop is not Rust around each reduction. `false` (output untouched) where that
/// does not hold.
pub(super) fn fast_blocks(
    g: &Conv2dGeometry,
    params: &ConvI8Params<'_>,
    ops: &mut Operands<'_>,
    mut fill: impl FnMut(&[i8], &mut [[u32; COLS]], usize, usize),
) -> bool {
    let (input, weights, bias) = (ops.input, ops.weights, ops.bias);
    let (output, scratch) = (&mut *ops.output, &mut *ops.scratch);
    let k = g.reduction_len();
    if g.groups != 1 || k >= 1 << 14 || params.position_bias.is_some() || scratch.len() < scratch_words(g) {
        return false;
    }
    // Non-zero for a validated geometry (`k >= 1`, `out_w >= 1`); as `NonZeroUsize` the row
    // splits have no panic path.
    let dims = (NonZeroUsize::new(k), NonZeroUsize::new(k.div_ceil(4)));
    let (Some(k), Some(groups4)) = dims else { return false };
    // Accumulator bound without a pass over the weights (`fast_requant_for_channel`).
    let Some((chan, rest)) = scratch.split_at_mut_checked(4 * g.out_c) else { return false };
    let chan = chan.as_chunks_mut::<4>().0;
    for (c, (&b, &r)) in chan.iter_mut().zip(bias.iter().zip(params.requant)) {
        let Some(fr) = fast_requant_for_channel(r, params.output_zero_point, b, k.get()) else { return false };
        let [m, a, e] = fr.to_words();
        // Word 0 (the doubled effective bias) is filled per weight chunk.
        *c = [b as u32, m, a, e];
    }
    let zp_in = params.input_zero_point;
    let mut fill = |cols: &mut [[u32; COLS]], start: usize, n: usize| fill(input, cols, start, n);
    let blocks = Blocks { k, groups4, npix: g.out_h * g.out_w, out_c: g.out_c, chunk: chunk_channels(g) };
    with_epilogue!(params, |finish, full| run(blocks, weights, output, chan, zp_in, rest, full, finish, &mut fill));
    true
}

/// The shape of [`run`]'s loops: reduction length `k`, its groups of 4 (`ceil(k / 4)`), output
/// pixels and channels, and the channels per weight chunk.
#[derive(Clone, Copy)]
struct Blocks {
    k: NonZeroUsize,
    groups4: NonZeroUsize,
    npix: usize,
    out_c: usize,
    chunk: usize,
}

/// Expands one OHWI weight row into `SMLAD` pairs ([`row_words`], [`expand_weight_word`]),
/// doubled when `DOUBLED` (2 w fits 16 bits), and returns the sum of the (doubled) weights for
/// the effective bias: two `SMLAD` against `(1, 1)` per word instead of a second pass over the
/// bytes (exact: `|2 sum| <= 2^8 k < 2^31`).
#[inline(always)]
pub(super) fn expand_row<const DOUBLED: bool>(row: &[i8], dst: &mut [[u32; 2]]) -> i32 {
    const ONES: u32 = 0x0001_0001;
    let mut sum = 0;
    let mut put = |d: &mut [u32; 2], word: u32| {
        let [mut a, mut b] = expand_weight_word(word);
        if DOUBLED {
            (a, b) = (sadd16(a, a), sadd16(b, b));
        }
        sum = smlad(b, ONES, smlad(a, ONES, sum));
        *d = [a, b];
    };
    let (w4, last) = row_words(row);
    for (d, w) in dst.iter_mut().zip(w4) {
        put(d, load_word(w));
    }
    if let (Some(w), Some(d)) = (last, dst.get_mut(w4.len())) {
        put(d, w);
    }
    sum
}

/// The loop nest, specialised per activation kind (`finish` clamps and maps to int8); `fill`
/// builds each block's im2col columns.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn run(
    Blocks { k: k_nz, groups4: groups4_nz, npix, out_c, chunk }: Blocks,
    weights: &[i8],
    output: &mut [i8],
    chan: &mut [[u32; 4]],
    zp_in: i32,
    rest: &mut [u32],
    full_range: bool,
    finish: impl Fn(i32) -> i8,
    fill: &mut impl FnMut(&mut [[u32; COLS]], usize, usize),
) {
    let (k, groups4) = (k_nz.get(), groups4_nz.get());
    let (wexp, cols) = rest.split_at_mut((2 * groups4 * chunk).min(rest.len()));
    let wexp = wexp.as_chunks_mut::<2>().0;
    let cols = cols.as_chunks_mut::<COLS>().0;
    let cols = match cols.get_mut(..groups4) {
        Some(c) => c,
        None => return,
    };
    let mut c0 = 0;
    while c0 < out_c {
        let c1 = (c0 + chunk).min(out_c);
        let len = c1 - c0;
        let wrows = weights.get(c0 * k..c1 * k).unwrap_or(&[]);
        let rows = row_pairs(&mut *wexp, groups4_nz, wrows, k_nz);
        for ((dst, row), c) in rows.zip(chan.get_mut(c0..c1).unwrap_or(&mut [])) {
            // The doubled effective bias 2 (bias - zp_in sum(w)), exact (|.| < 2^31 by the
            // accumulator bound).
            let sum2 = expand_row::<true>(row, dst);
            c[0] = (c[0] as i32).wrapping_mul(2).wrapping_sub(zp_in.wrapping_mul(sum2)) as u32;
        }
        let wexp = wexp.get(..len * groups4).unwrap_or(&[]);
        let chans = chan.get(c0..c1).unwrap_or(&[]);
        let mut start = 0;
        while start < npix {
            let n = N.min(npix - start);
            fill(cols, start, n);
            let first = start * out_c + c0;
            let block = if n == N { output.get_mut(first..first + 3 * out_c + len) } else { None };
            if let Some(block) = block {
                pointwise_block(wexp, groups4, cols, chans, block, out_c);
                if !full_range {
                    // `finish` clamps into `[act_min, act_max]`, inside the int8 range the block
                    // already saturated to, so clamping the saturated value is the same.
                    for row in block.chunks_mut(out_c) {
                        for y in row.iter_mut().take(len) {
                            *y = finish(i32::from(*y));
                        }
                    }
                }
            } else {
                // Partial block (the last `npix % 4` pixels): columns `n..4` hold stale data
                // whose sums are discarded.
                for (o, (wrow, ch)) in wexp.chunks_exact(groups4).zip(chans).enumerate() {
                    let acc = dot_groups_from(ch[0] as i32, wrow, cols);
                    let fr = FastRequant::from_words(&ch[1..]);
                    for (j, &a) in acc.iter().enumerate().take(n) {
                        if let Some(y) = output.get_mut((start + j) * out_c + c0 + o) {
                            *y = finish(fr.apply(a));
                        }
                    }
                }
            }
            start += n;
        }
        c0 = c1;
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::vec;
    use std::vec::Vec;

    use proptest::prelude::*;

    use super::*;
    use crate::nn::conv2d_i8_scratch_words;
    use crate::nn::requant::{MAX_RIGHT_SHIFT, Requant};
    use crate::nn::test_support::{Xorshift, assert_int8_matches_reference, plain_i8_params, reference_i8};

    fn ops<'a>(
        input: &'a [i8],
        weights: &'a [i8],
        bias: &'a [i32],
        output: &'a mut [i8],
        scratch: &'a mut [u32],
    ) -> Operands<'a> {
        Operands { input, weights, bias, output, scratch }
    }

    fn geometry(in_h: usize, in_w: usize, in_c: usize, out_c: usize, stride: usize) -> Conv2dGeometry {
        Conv2dGeometry::simple(in_h, in_w, in_c, out_c, 1, stride, 0)
    }

    /// Runs the 1x1 kernel directly (asserting that it takes the case) and the reference.
    fn case(g: &Conv2dGeometry, seed: u64, lut_kind: u8, wide_requant: bool) {
        let mut rng = Xorshift::new(seed);
        let input = rng.bytes(g.input_len());
        let weights = rng.bytes(g.weight_len());
        let bias: Vec<i32> = (0..g.out_c).map(|_| i32::from(rng.byte()) * 397).collect();
        let requant: Vec<Requant> = (0..g.out_c)
            .map(|o| {
                let shift = if wide_requant { -1 - (o as i32 * 7) % MAX_RIGHT_SHIFT } else { -8 - (o as i32 % 4) };
                Requant { multiplier: (1 << 30) + ((o as i64 * 40_503_001) % (1 << 30)) as i32, shift }
            })
            .collect();
        let lut: [i8; 256] = core::array::from_fn(|i| (i as u8).wrapping_mul(37) as i8);
        let (a, b) = (rng.byte(), rng.byte());
        let (act_min, act_max) = if lut_kind == 0 { (-128, 127) } else { (a.min(b), a.max(b)) };
        let params = ConvI8Params {
            input_zero_point: i32::from(rng.byte()),
            output_zero_point: i32::from(rng.byte()),
            requant: &requant,
            act_min,
            act_max,
            lut: (lut_kind == 2).then_some(&lut),
            position_bias: None,
        };
        let want = reference_i8(g, &params, &input, &weights, &bias);
        let mut got = vec![0x55i8; g.output_len()];
        let mut scratch = vec![0xDEAD_BEEFu32; conv2d_i8_scratch_words(g)];
        assert!(scratch_words(g) <= scratch.len());
        assert!(conv1x1_i8(g, &params, &mut ops(&input, &weights, &bias, &mut got, &mut scratch)), "{g:?}");
        assert_eq!(got, want, "geometry {g:?}");
        // And through the public entry point.
        assert_int8_matches_reference(g, &params, &input, &weights, &bias);
    }

    #[test]
    fn expand_row_pairs_and_sums() {
        let row: Vec<i8> = (0..11).map(|v| (v * 37 - 128) as i8).collect();
        for n in 1..=row.len() {
            let r = &row[..n];
            let mut dst = vec![[0xFFFF_FFFFu32; 2]; n.div_ceil(4)];
            let sum: i32 = r.iter().map(|&w| i32::from(w)).sum();
            assert_eq!(expand_row::<false>(r, &mut dst), sum, "n = {n}");
            let half = |word: u32, hi: bool| i32::from((word >> (16 * u32::from(hi))) as u16 as i16);
            for (k, &w) in row.iter().enumerate().take(4 * dst.len()) {
                // Pair (w0, w2), (w1, w3) per word; the padding is 0.
                let [p02, p13] = dst[k / 4];
                let got = if k % 2 == 0 { half(p02, k % 4 == 2) } else { half(p13, k % 4 == 3) };
                assert_eq!(got, if k < n { i32::from(w) } else { 0 }, "n = {n}, k = {k}");
            }
            let mut doubled = vec![[0u32; 2]; n.div_ceil(4)];
            assert_eq!(expand_row::<true>(r, &mut doubled), 2 * sum, "n = {n}");
            for (d, e) in doubled.iter().zip(&dst) {
                assert_eq!(*d, [sadd16(e[0], e[0]), sadd16(e[1], e[1])]);
            }
        }
    }

    #[test]
    fn benchmark_shape_and_chunking() {
        case(&geometry(8, 14, 64, 64, 1), 1, 0, false);
        case(&geometry(8, 14, 64, 64, 1), 2, 0, true);
        // 1024 expanded words per channel: 8 channels per chunk, 3 chunks (last partial).
        case(&geometry(1, 3, 2048, 19, 1), 3, 1, false);
        case(&geometry(3, 5, 12, 7, 2), 4, 2, true);
    }

    #[test]
    fn declines_what_it_does_not_take() {
        let g = geometry(2, 3, 8, 5, 1);
        let input = vec![1i8; g.input_len()];
        let weights = vec![1i8; g.weight_len()];
        let rq = vec![Requant { multiplier: 1 << 30, shift: 0 }; 5];
        let p = plain_i8_params(&rq);
        let mut out = vec![0i8; g.output_len()];
        let mut scratch = vec![0u32; conv2d_i8_scratch_words(&g)];
        assert!(!conv1x1_i8(&g, &p, &mut ops(&input, &weights, &[0; 5], &mut out, &mut scratch)));
        // An accumulator bound of 2^30 or more.
        let rq = vec![Requant { multiplier: 1 << 30, shift: -4 }; 5];
        let p = ConvI8Params { requant: &rq, ..p };
        assert!(!conv1x1_i8(&g, &p, &mut ops(&input, &weights, &[1 << 30; 5], &mut out, &mut scratch)));
        assert!(conv1x1_i8(&g, &p, &mut ops(&input, &weights, &[0; 5], &mut out, &mut scratch)));
        assert!(!handles(&Conv2dGeometry::simple(2, 3, 6, 5, 1, 1, 0)));
        assert!(!handles(&Conv2dGeometry::simple(2, 3, 8, 5, 1, 1, 1)));
        assert!(!handles(&Conv2dGeometry::simple(2, 3, 8, 5, 3, 1, 1)));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// Odd pixel counts (partial blocks), any output channel count, strides 1-2, all
        /// activation kinds.
        #[test]
        fn pointwise_bit_exact(
            in_h in 1usize..7, in_w in 1usize..9, c4 in 1usize..6, out_c in 1usize..21,
            stride in 1usize..3, lut_kind in 0u8..3, wide in any::<bool>(), seed in any::<u64>(),
        ) {
            case(&geometry(in_h, in_w, 4 * c4, out_c, stride), seed, lut_kind, wide);
        }
    }
}
