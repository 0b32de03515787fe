//! The dense int8 convolution (one group) on AVX2. Bit-identical with
//! [`crate::nn::reference::conv2d_i8`]: the same integer sum (every addition wraps mod 2^32, and
//! the sum of a validated geometry fits in `i32`, so the order does not matter) and the same
//! output stage (`ConvI8Params::finish`, or [`super::requantize8`] for 8 channels at a time).
//!
//! - **im2col in i16**: one row per output pixel, `x - input_zero_point` per reduction value in
//!   the packed weights' order (tap-major, then channel), padding taps 0, the row zero-padded to a
//!   multiple of 16. Built once per call into a thread-local buffer, so every channel reads it.
//! - **Tiles of [`MR`] pixels x [`NR`] channels**, `MR * NR` vector accumulators of 8 `i32`
//!   lanes. Each step of 16 reduction values widens 16 weights of a channel straight from the
//!   packed OHWI row (`VPMOVSXBW`; no weight repacking, so nothing is prepared per model) and
//!   multiplies them with the 16 values of each pixel (`VPMADDWD`: 8 lanes of two products;
//!   `|x - zp| <= 255` and `|w| <= 128`, so a pair is below 2^16 and exact). A reduction length
//!   that is not a multiple of 16 takes one more step with the channel's last weights zero-padded
//!   (once per call). The lanes are summed at the end of the tile (`VPHADDD`). 3 x 3 measured
//!   fastest of 3 x 3, 3 x 4, 4 x 3, 2 x 4 and 5 x 2 on ResNet-18 (3 x 4 and 4 x 3 spill).
//! - **Channel blocks of [`CHANNEL_BLOCK`] outer**, pixels inner, the block's channels innermost:
//!   a tile's columns stay in L1 while the block's channels pass.
//! - **Output stage** over all integer sums at the end: bias, position bias, then the
//!   requantisation 8 channels at a time where every channel has a right shift, else per value.

use core::arch::x86_64::{
    __m128i, __m256i, _mm_add_epi32, _mm256_add_epi32, _mm256_castsi256_si128, _mm256_cvtepi8_epi16,
    _mm256_extracti128_si256, _mm256_hadd_epi32, _mm256_madd_epi16, _mm256_setzero_si256,
};
use std::cell::RefCell;
use std::vec::Vec;

use super::{Lanes8, OutputStage, requantize8};
use crate::nn::conv_params::ConvI8Params;
use crate::nn::shape::Conv2dGeometry;

/// Output pixels per tile.
pub const MR: usize = 3;
/// Output channels per tile.
pub const NR: usize = 3;
/// Output channels per block (the outer loop).
pub const CHANNEL_BLOCK: usize = 64;
/// i16 values per vector (and reduction values per step).
const LANES: usize = 16;

/// One 16-value block of an im2col row.
type Block = [i16; LANES];

/// The buffers of one call, reused across calls on this thread.
#[derive(Default)]
struct Buffers {
    /// The im2col rows.
    cols: Vec<Block>,
    /// Each channel's last `K % 16` weights, zero-padded to a block.
    tails: Vec<[i8; LANES]>,
    /// The integer sums, `[pixel][channel]`.
    sums: Vec<i32>,
}

std::thread_local! {
    static BUFFERS: RefCell<Buffers> = RefCell::new(Buffers::default());
}

/// `true` if this path takes the convolution: one group, more than one input channel per group
/// (not depthwise) and AVX2 on this CPU.
pub fn handles(g: &Conv2dGeometry) -> bool {
    g.groups == 1 && g.in_c > 1 && super::available()
}

/// The slices of one call, their lengths checked against the geometry by the caller
/// ([`crate::nn::conv2d_i8`]).
pub struct ConvOperands<'a> {
    /// `g.input_len()` values.
    pub input: &'a [i8],
    /// `g.weight_len()` values, packed OHWI.
    pub weights: &'a [i8],
    /// `g.out_c` values.
    pub bias: &'a [i32],
    /// `g.output_len()` values.
    pub output: &'a mut [i8],
}

/// The convolution of [`crate::nn::conv2d_i8`] when [`handles`] is true (operands checked there;
/// a short slice gives zeros in the affected outputs, never a panic).
pub fn conv(g: &Conv2dGeometry, params: &ConvI8Params<'_>, ops: ConvOperands<'_>) {
    let (k, blocks) = (g.reduction_len(), g.reduction_len().div_ceil(LANES));
    BUFFERS.with_borrow_mut(|b| {
        im2col(g, params.input_zero_point, ops.input, blocks, &mut b.cols);
        b.tails.clear();
        b.tails.extend(ops.weights.chunks_exact(k).map(|row| {
            let mut t = [0i8; LANES];
            for (d, &s) in t.iter_mut().zip(row.get(k / LANES * LANES..).unwrap_or(&[])) {
                *d = s;
            }
            t
        }));
        b.sums.clear();
        b.sums.resize(g.output_len(), 0);
        let operands = TileOperands { cols: &b.cols, weights: ops.weights, tails: &b.tails };
        // SAFETY: `handles` (the caller's condition for calling this function) detected AVX2 on
        // the running CPU, which is all `tiles` and `requantize` need
        // (`#[target_feature(enable = "avx2")]`).
        unsafe {
            tiles(g, &operands, blocks, &mut b.sums);
            requantize(g, params, ops.bias, &b.sums, ops.output);
        }
    });
}

/// What the tiles read.
struct TileOperands<'a> {
    cols: &'a [Block],
    weights: &'a [i8],
    tails: &'a [[i8; LANES]],
}

/// Fills `cols` with the im2col rows (`blocks` blocks per output pixel) of `x - zp` in i16.
fn im2col(g: &Conv2dGeometry, zp: i32, input: &[i8], blocks: usize, cols: &mut Vec<Block>) {
    cols.resize(g.out_h * g.out_w * blocks, [0; LANES]);
    let zp = zp as i16;
    super::im2col(g, input, cols.as_flattened_mut(), blocks * LANES, 0, |dst: &mut [i16], src: &[i8]| {
        for (d, &s) in dst.iter_mut().zip(src) {
            *d = i16::from(s) - zp;
        }
    });
}

/// Every tile of the output: channel blocks outer, then pixels, then the block's channels.
///
/// # Safety
/// The CPU must support AVX2.
#[target_feature(enable = "avx2")]
unsafe fn tiles(g: &Conv2dGeometry, ops: &TileOperands<'_>, blocks: usize, sums: &mut [i32]) {
    let (pixels, oc, k) = (g.out_h * g.out_w, g.out_c, g.reduction_len());
    let at = Tile { blocks, k, oc };
    for c0 in (0..oc).step_by(CHANNEL_BLOCK) {
        let c_end = (c0 + CHANNEL_BLOCK).min(oc);
        for p in (0..pixels).step_by(MR) {
            let rows = (pixels - p).min(MR);
            for c in (c0..c_end).step_by(NR) {
                let chans = (c_end - c).min(NR);
                macro_rules! tile {
                    ($($r:literal, $c:literal);*) => {
                        match (rows, chans) {
                            $(($r, $c) => {
                                let tile = tile_sums::<$r, $c>(at, ops, p, c);
                                store(at, &tile, sums, p, c);
                            })*
                            _ => {}
                        }
                    };
                }
                tile!(3, 3; 3, 2; 3, 1; 2, 3; 2, 2; 2, 1; 1, 3; 1, 2; 1, 1);
            }
        }
    }
}

const _: () = assert!(MR == 3 && NR == 3, "`tiles` matches every tile size up to 3 x 3");

/// The sizes every tile shares.
#[derive(Debug, Clone, Copy)]
struct Tile {
    /// im2col blocks per pixel.
    blocks: usize,
    /// Reduction length (weights per channel).
    k: usize,
    /// Output channels.
    oc: usize,
}

/// The integer sums `sum w (x - zp)` of pixels `p .. p + R` and channels `c .. c + C`
/// (`[0; C]` rows if an operand is too short, which the dispatcher's checks rule out).
#[target_feature(enable = "avx2")]
fn tile_sums<const R: usize, const C: usize>(at: Tile, ops: &TileOperands<'_>, p: usize, c: usize) -> [[i32; C]; R] {
    let full = at.k / LANES;
    let x: [&[Block]; R] =
        core::array::from_fn(|r| ops.cols.get((p + r) * at.blocks..(p + r + 1) * at.blocks).unwrap_or(&[]));
    let w: [&[i8]; C] = core::array::from_fn(|j| ops.weights.get((c + j) * at.k..(c + j + 1) * at.k).unwrap_or(&[]));
    if x.iter().any(|r| r.len() != at.blocks || r.len() < full) || w.iter().any(|r| r.len() != at.k) {
        return [[0; C]; R];
    }
    let w16: [&[[i8; LANES]]; C] = w.map(|r| r.as_chunks::<LANES>().0);
    let mut acc = [[_mm256_setzero_si256(); C]; R];
    for m in 0..full {
        for (j, wj) in w16.iter().enumerate() {
            // SAFETY: `m < full`, and each weight row has exactly `k` values, `full` chunks.
            let wv = _mm256_cvtepi8_epi16(bytemuck::cast::<[i8; LANES], __m128i>(*unsafe { wj.get_unchecked(m) }));
            for (a, xr) in acc.iter_mut().zip(&x) {
                // SAFETY: `m < full <= blocks`, the length of every column row (checked above).
                let xv: __m256i = bytemuck::cast(*unsafe { xr.get_unchecked(m) });
                a[j] = _mm256_add_epi32(a[j], _mm256_madd_epi16(xv, wv));
            }
        }
    }
    if !at.k.is_multiple_of(LANES) {
        // The last, partial step: weights zero-padded (the columns are zero there too).
        for j in 0..C {
            let tail = ops.tails.get(c + j).copied().unwrap_or([0; LANES]);
            let wv = _mm256_cvtepi8_epi16(bytemuck::cast::<[i8; LANES], __m128i>(tail));
            for (a, xr) in acc.iter_mut().zip(&x) {
                let xv: __m256i = bytemuck::cast(xr.get(full).copied().unwrap_or([0; LANES]));
                a[j] = _mm256_add_epi32(a[j], _mm256_madd_epi16(xv, wv));
            }
        }
    }
    acc.map(|a| horizontal_sums(a))
}

/// The lane sums of up to 4 accumulators (wrapping), by `VPHADDD`.
#[target_feature(enable = "avx2")]
fn horizontal_sums<const C: usize>(a: [__m256i; C]) -> [i32; C] {
    let v = |j: usize| a.get(j).copied().unwrap_or(_mm256_setzero_si256());
    let h = _mm256_hadd_epi32(_mm256_hadd_epi32(v(0), v(1)), _mm256_hadd_epi32(v(2), v(3)));
    let s: [i32; 4] = bytemuck::cast(_mm_add_epi32(_mm256_castsi256_si128(h), _mm256_extracti128_si256::<1>(h)));
    core::array::from_fn(|j| s.get(j).copied().unwrap_or(0))
}

const _: () = assert!(NR <= 4, "horizontal_sums reduces up to 4 accumulators");

/// Writes the integer sums of a tile into `sums` (`[pixel][channel]`).
fn store<const R: usize, const C: usize>(at: Tile, tile: &[[i32; C]; R], sums: &mut [i32], p: usize, c: usize) {
    for (r, row) in tile.iter().enumerate() {
        let at_row = (p + r) * at.oc + c;
        for (d, &v) in sums.get_mut(at_row..at_row + C).unwrap_or(&mut []).iter_mut().zip(row) {
            *d = v;
        }
    }
}

/// The output stage over all sums: `bias + position bias + sum`, then
/// [`ConvI8Params::finish`]'s requantisation, clamp and table, 8 channels per vector where every
/// channel has a right shift (`shift <= 0`, the usual case), else per value.
///
/// The vector form is the scalar one, lane by lane: `SaturatingRoundingDoublingHighMul` as
/// `(x * m + 2^30) >> 31` on 64-bit products (`VPMULDQ` on the even and the odd lanes; the one
/// saturating case needs `m = i32::MIN`, and valid multipliers are `>= 0`), `RoundingDivideByPOT`
/// with per-lane shifts (`VPSRAVD`), then the clamp. The output zero point is added after
/// clamping the value to `[-2^16, 2^16]`: outside that range the int8 clamp gives the same
/// result as the scalar saturating add, and inside it the addition cannot overflow.
#[target_feature(enable = "avx2")]
pub(super) fn requantize(g: &Conv2dGeometry, params: &ConvI8Params<'_>, bias: &[i32], sums: &[i32], output: &mut [i8]) {
    let oc = g.out_c;
    // Per group of 8 channels, once per call: the biases and the requantisation lanes (all
    // groups in vectors, or none when a channel has a left shift).
    let stage: Vec<(__m256i, Lanes8)> = (0..oc / 8)
        .map_while(|q| {
            let rq = |l: usize| params.requant.get(8 * q + l).copied().unwrap_or(crate::nn::requant::Requant::IDENTITY);
            let b: [i32; 8] = core::array::from_fn(|l| bias.get(8 * q + l).copied().unwrap_or(0));
            Lanes8::new(rq).map(|lanes| (bytemuck::cast(b), lanes))
        })
        .collect();
    let stage = if stage.len() == oc / 8 { stage } else { Vec::new() };
    let lanes = 8 * stage.len();
    let clamp = OutputStage {
        zero_point: params.output_zero_point,
        min: i32::from(params.act_min),
        max: i32::from(params.act_max),
    };
    for (p, (row, out)) in sums.chunks_exact(oc).zip(output.chunks_exact_mut(oc)).enumerate() {
        let pb = params.position_bias.and_then(|m| m.get(p * oc..(p + 1) * oc));
        let (row8, out8) = (row.as_chunks::<8>().0, out.as_chunks_mut::<8>().0);
        let pb8 = pb.map_or(&[][..], |m| m.as_chunks::<8>().0);
        for (q, ((st, s), o)) in stage.iter().zip(row8).zip(out8).enumerate() {
            let mut acc = _mm256_add_epi32(st.0, bytemuck::cast(*s));
            if let Some(v) = pb8.get(q) {
                acc = _mm256_add_epi32(acc, bytemuck::cast(*v));
            }
            let y: [i32; 8] = bytemuck::cast(requantize8(acc, st.1, clamp));
            *o = y.map(|v| match params.lut {
                Some(t) => crate::nn::activation::lut_lookup(t, v as i8),
                None => v as i8,
            });
        }
        for o in lanes..oc {
            let (Some(&b), Some(&rq), Some(&s)) = (bias.get(o), params.requant.get(o), row.get(o)) else { continue };
            let pbo = pb.and_then(|m| m.get(o)).copied().unwrap_or(0);
            if let Some(y) = out.get_mut(o) {
                *y = params.finish(b.wrapping_add(pbo).wrapping_add(s), rq);
            }
        }
    }
}

#[cfg(test)]
pub(super) mod tests {
    use std::vec;
    use std::vec::Vec;

    use proptest::prelude::*;

    use super::*;
    use crate::nn::requant::Requant;
    use crate::nn::test_support::{Xorshift, dilated, reference_i8};
    use crate::nn::{conv2d_i8, conv2d_i8_scratch_words};

    /// One random case: the host path (taken whenever this CPU has AVX2) against the reference.
    fn case(g: &Conv2dGeometry, seed: u64, zp_in: i8, lut_kind: u8, position_bias: bool, left_shifts: bool) {
        case_with(g, seed, zp_in, lut_kind, position_bias, left_shifts, |g, params, input, weights, bias, out| {
            let mut scratch = vec![0xDEAD_BEEFu32; conv2d_i8_scratch_words(g)];
            conv2d_i8(g, params, input, weights, bias, out, &mut scratch).unwrap();
        });
    }

    /// The convolution `run` (`input`, `weights`, `bias` into `out`) against the reference on
    /// one random case, bit for bit.
    pub(in crate::nn::x86_avx2) fn case_with(
        g: &Conv2dGeometry,
        seed: u64,
        zp_in: i8,
        lut_kind: u8,
        position_bias: bool,
        left_shifts: bool,
        run: impl Fn(&Conv2dGeometry, &ConvI8Params<'_>, &[i8], &[i8], &[i32], &mut [i8]),
    ) {
        let mut rng = Xorshift::new(seed);
        let (input, weights) = (rng.bytes(g.input_len()), rng.bytes(g.weight_len()));
        // Biases from small to near the i32 range (so the output stage saturates too); shifts over
        // the whole right-shift range, and with `left_shifts` some left shifts (the per-value path).
        let bias: Vec<i32> = (0..g.out_c).map(|o| (rng.next_u64() as i32) >> (o % 24)).collect();
        let map: Vec<i32> = (0..g.bias_map_len()).map(|_| (rng.next_u64() as i32) >> 14).collect();
        let requant: Vec<Requant> = (0..g.out_c)
            .map(|o| {
                let multiplier = if o % 11 == 10 { 0 } else { (1 << 30) + (rng.next_u64() % (1 << 30)) as i32 };
                let lowest = if left_shifts { -28 } else { -31 };
                Requant { multiplier, shift: lowest + (rng.next_u64() % 32) as i32 }
            })
            .collect();
        let lut: [i8; 256] = core::array::from_fn(|i| (i as u8).wrapping_mul(37) as i8);
        let (a, b) = (rng.byte(), rng.byte());
        let (act_min, act_max) = if lut_kind == 0 { (-128, 127) } else { (a.min(b), a.max(b)) };
        let params = ConvI8Params {
            input_zero_point: i32::from(zp_in),
            output_zero_point: i32::from(rng.byte()),
            requant: &requant,
            act_min,
            act_max,
            lut: (lut_kind == 2).then_some(&lut),
            position_bias: position_bias.then_some(&map[..]),
        };
        let want = reference_i8(g, &params, &input, &weights, &bias);
        let mut got = vec![0x55i8; g.output_len()];
        run(g, &params, &input, &weights, &bias, &mut got);
        assert_eq!(got, want, "geometry {g:?}");
    }

    #[test]
    fn avx2_is_taken_where_the_cpu_has_it() {
        let g = Conv2dGeometry::simple(4, 4, 8, 8, 3, 1, 1);
        assert_eq!(handles(&g), std::is_x86_feature_detected!("avx2"));
        assert!(!handles(&g.with_groups(2)));
        std::eprintln!("x86_avx2::conv: AVX2 {}", if handles(&g) { "present, path tested" } else { "absent" });
    }

    /// ResNet's stem (7x7 stride 2, 3 channels, K = 147, odd), a 3x3 block, a strided 1x1, a deep
    /// narrow layer (K = 4608 over 2 pixels), each with tile remainders in both directions; the
    /// arguments of [`case_with`].
    pub(in crate::nn::x86_avx2) fn known_shapes() -> [(Conv2dGeometry, u64, i8, u8, bool, bool); 4] {
        [
            (Conv2dGeometry::simple(16, 20, 3, 13, 7, 2, 3), 1, -3, 0, false, false),
            (Conv2dGeometry::simple(9, 11, 32, 70, 3, 1, 1), 2, 17, 1, true, false),
            (Conv2dGeometry::simple(8, 10, 64, 33, 1, 2, 0), 3, -128, 2, false, true),
            (Conv2dGeometry::simple(1, 2, 512, 6, 3, 1, 1), 4, 127, 0, false, false),
        ]
    }

    #[test]
    fn known_shapes_match_the_reference() {
        for (g, seed, zp_in, lut_kind, position_bias, left_shifts) in known_shapes() {
            case(&g, seed, zp_in, lut_kind, position_bias, left_shifts);
        }
    }

    /// Random cases of one group: borders, strides, dilation, reduction lengths around multiples
    /// of 16, tile remainders, zero points, clamps, tables, the position bias and left shifts, as
    /// the arguments of [`case_with`] after the geometry.
    pub(in crate::nn::x86_avx2) fn cases() -> impl Strategy<Value = (Conv2dGeometry, u64, i8, u8, bool, bool)> {
        let geometry = (1usize..9, 1usize..12, 1usize..40, 1usize..20, 1usize..4, 1usize..3, 0usize..3, 1usize..3)
            .prop_filter_map("valid dilated geometry", |(h, w, c, oc, k, stride, pad, dil)| {
                dilated(Conv2dGeometry::simple(h, w, c, oc, k, stride, pad), dil)
            });
        (geometry, any::<u64>(), any::<i8>(), 0u8..3, any::<bool>(), any::<bool>())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        /// Every case of [`cases`] on the dispatcher (the AVX2 path where the CPU has it).
        #[test]
        fn matches_the_reference((g, seed, zp, lut_kind, pb, left) in cases()) {
            case(&g, seed, zp, lut_kind, pb, left);
        }
    }
}
